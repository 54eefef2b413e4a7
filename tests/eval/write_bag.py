#!/usr/bin/python3
"""Writes a ROS 1 bag for the tests with Debian's python3-rosbag, from a spec file.

    write_bag.py SPEC OUT COMPRESSION [--unindexed COPY] [--wrong-md5 TOPIC]

COMPRESSION is none, bz2 or lz4. Each SPEC line is one message, in the order recorded;
times are SECS:NSECS (record time, then header stamp):

    compressed TOPIC REC STAMP FILE FORMAT...            sensor_msgs/CompressedImage, FILE's bytes
    image TOPIC REC STAMP ENCODING WIDTH HEIGHT FILE     sensor_msgs/Image, FILE's bytes as pixels
    odom TOPIC REC STAMP V_TRANS V_ROT                   nav_msgs/Odometry (the twist)
    twist TOPIC REC STAMP V_TRANS V_ROT                  geometry_msgs/Twist (a type the reader refuses)

The messages are serialised here by hand (ROS 1's wire format: little endian, strings and
arrays as a uint32 count then the items) and written raw, so Debian's python3-rosbag is all
it needs. --unindexed writes COPY, the bag as it is before it is closed, as a recorder that was
killed leaves it; --wrong-md5 records TOPIC with another md5sum, as another version of
its message would.
"""
import argparse
import shutil
import struct

import genpy
import rosbag

SEP = "\n" + "=" * 80 + "\n"
HEADER = "MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n"
VECTOR3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
# type: (md5sum, definition as ROS 1 records it, comments left out). The md5sums are those
# of the message headers the C++ reader is built with.
TYPES = {
    "sensor_msgs/CompressedImage": (
        "8f7a12909da2c9d3332d540a0977563f",
        "Header header\nstring format\nuint8[] data\n" + SEP + HEADER),
    "sensor_msgs/Image": (
        "060021388200f6f0f447d0fcd9c64743",
        "Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\n"
        "uint8[] data\n" + SEP + HEADER),
    "nav_msgs/Odometry": (
        "cd5e73d190d741a2f92e81eda573aca7",
        "Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
        "geometry_msgs/TwistWithCovariance twist\n" + SEP + HEADER
        + SEP + "MSG: geometry_msgs/PoseWithCovariance\nPose pose\nfloat64[36] covariance\n"
        + SEP + "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n"
        + SEP + "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
        + SEP + "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
        + SEP + "MSG: geometry_msgs/TwistWithCovariance\nTwist twist\nfloat64[36] covariance\n"
        + SEP + "MSG: geometry_msgs/Twist\nVector3 linear\nVector3 angular\n" + SEP + VECTOR3),
    "geometry_msgs/Twist": (
        "9f195f881246fdfa2798d1d3eebca84a",
        "Vector3 linear\nVector3 angular\n" + SEP + VECTOR3),
}
KINDS = {"compressed": "sensor_msgs/CompressedImage", "image": "sensor_msgs/Image",
         "odom": "nav_msgs/Odometry", "twist": "geometry_msgs/Twist"}


def string(data):
    data = data.encode() if isinstance(data, str) else bytes(data)
    return struct.pack("<I", len(data)) + data


def time(text):
    secs, nsecs = text.split(":")
    return genpy.Time(int(secs), int(nsecs))


def header(seq, stamp, frame_id):
    return struct.pack("<III", seq, stamp.secs, stamp.nsecs) + string(frame_id)


def message(kind, seq, stamp, args):
    if kind == "compressed":
        path, fmt = args[0], " ".join(args[1:])  # image_transport's formats have spaces
        return header(seq, stamp, "camera") + string(fmt) + string(open(path, "rb").read())
    if kind == "image":
        encoding, width, height, path = args
        width, height = int(width), int(height)
        step = width * (1 if encoding == "mono8" else 3)
        return (header(seq, stamp, "camera") + struct.pack("<II", height, width) + string(encoding)
                + struct.pack("<BI", 0, step) + string(open(path, "rb").read()))
    v, w = float(args[0]), float(args[1])
    twist = struct.pack("<6d", v, 0, 0, 0, 0, w)
    if kind == "twist":
        return twist
    pose = struct.pack("<7d", 0, 0, 0, 0, 0, 0, 1) + bytes(36 * 8)
    return header(seq, stamp, "odom") + string("base_link") + pose + twist + bytes(36 * 8)


class _PyType:
    """What Bag.write(raw=True) reads of a message class: its md5sum."""

    def __init__(self, md5):
        self._md5sum = md5


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("spec")
    parser.add_argument("out")
    parser.add_argument("compression", choices=["none", "bz2", "lz4"])
    parser.add_argument("--unindexed", default="")
    parser.add_argument("--wrong-md5", default="")
    args = parser.parse_args()
    seqs = {}
    with rosbag.Bag(args.out, "w", compression=args.compression) as bag:
        for line in open(args.spec):
            fields = line.split()
            if not fields or fields[0].startswith("#"):
                continue
            kind, topic, record, stamp = fields[0], fields[1], time(fields[2]), time(fields[3])
            msg_type = KINDS[kind]
            md5, definition = TYPES[msg_type]
            if topic == args.wrong_md5:
                md5 = "0123456789abcdef0123456789abcdef"
            seq = seqs.get(topic, 0)
            seqs[topic] = seq + 1
            data = message(kind, seq, stamp, fields[4:])
            bag.write(topic, (msg_type, data, md5, _PyType(md5)), record, raw=True,
                      connection_header={"topic": topic, "type": msg_type, "md5sum": md5,
                                         "message_definition": definition, "callerid": "/write_bag"})
        if args.unindexed:
            bag.flush()
            shutil.copyfile(args.out, args.unindexed)


if __name__ == "__main__":
    main()
