"""A small Python API over the map server's gRPC services (proto/ratslam/v1/slam.proto).

    import ratslam
    with ratslam.Client("127.0.0.1:50051", token_file="token") as client:
        client.create_map("campus")
        for update in client.stream("campus", ratslam.folder_frames("frames/")):
            print(update.seq, update.pose.x, update.pose.y)
        print(client.stats("campus"))

Replies are the protobuf messages the server sends (PoseUpdate, MapStats, MapInfo, ...);
graph pages come as plain dataclasses. Every failure is a ratslam.RatslamError.
"""

from __future__ import annotations

import csv
import hashlib
import os
import tempfile
from dataclasses import dataclass, field
from typing import Iterable, Iterator, List, Optional, Sequence, Union

import grpc

from ratslam.errors import RatslamError, from_grpc
from ratslam.v1 import options_pb2, slam_pb2, slam_pb2_grpc

MODES = {
    "mapping": slam_pb2.OpenSession.MODE_MAPPING,
    "localization": slam_pb2.OpenSession.MODE_LOCALIZATION,
    "localize": slam_pb2.OpenSession.MODE_LOCALIZATION,
}

_CHUNK = 1 << 20  # bytes per import message


def image(pixels, encoding: Optional[str] = None) -> slam_pb2.Image:
    """An Image message from a numpy array (H x W grey, or H x W x 3, BGR unless
    encoding="rgb"), from the bytes of a PNG or JPEG file, or from such a file's path."""
    if isinstance(pixels, slam_pb2.Image):
        return pixels
    if isinstance(pixels, (str, os.PathLike)):
        with open(pixels, "rb") as f:
            pixels = f.read()
    if isinstance(pixels, (bytes, bytearray)):
        return slam_pb2.Image(data=bytes(pixels), encoding=slam_pb2.Image.ENCODING_PNG_OR_JPEG)
    shape = getattr(pixels, "shape", None)
    if shape is None or getattr(pixels, "dtype", None) is None or str(pixels.dtype) != "uint8":
        raise TypeError("an image is a uint8 numpy array, the bytes of a PNG or JPEG, or a file path")
    if len(shape) == 2:
        kind = slam_pb2.Image.ENCODING_GRAY8
    elif len(shape) == 3 and shape[2] == 3:
        kind = slam_pb2.Image.ENCODING_RGB8 if encoding == "rgb" else slam_pb2.Image.ENCODING_BGR8
    else:
        raise ValueError(f"an image array is H x W or H x W x 3, not {tuple(shape)}")
    import numpy  # only for arrays

    data = numpy.ascontiguousarray(pixels).tobytes()
    return slam_pb2.Image(data=data, encoding=kind, width=int(shape[1]), height=int(shape[0]))


def frame(pixels=None, *, timestamp: float, v_trans: float = 0.0, v_rot: float = 0.0,
          seq: Optional[int] = None) -> slam_pb2.Frame:
    """A Frame: an image (as image() takes it; None for odometry alone), its time in
    seconds, and the odometry since the previous frame (m/s forward, rad/s
    counter-clockwise). `seq` is given by stream() when left out."""
    f = slam_pb2.Frame(timestamp=timestamp, odometry=slam_pb2.Odometry(v_trans=v_trans, v_rot=v_rot))
    if pixels is not None:
        f.image.CopyFrom(image(pixels))
    if seq is not None:
        f.seq = seq
    return f


def folder_frames(path: Union[str, os.PathLike], rate_hz: float = 10.0) -> Iterator[slam_pb2.Frame]:
    """The frames of an image folder as ratslam-client streams them: its PNG and JPEG files
    in name order, sent as they are; times and odometry from odometry.csv (t, v_trans, v_rot,
    one row per image) when the folder has one, else frames `rate_hz` apart without motion."""
    path = os.fspath(path)
    names = sorted(n for n in os.listdir(path) if n.lower().endswith((".png", ".jpg", ".jpeg")))
    if not names:
        raise FileNotFoundError(f"{path} holds no .png or .jpg images")
    rows = None
    csv_path = os.path.join(path, "odometry.csv")
    if os.path.exists(csv_path):
        with open(csv_path, newline="") as f:
            rows = [(float(r["t"]), float(r["v_trans"]), float(r["v_rot"])) for r in csv.DictReader(f)]
        if len(rows) != len(names):
            raise ValueError(f"{csv_path} has {len(rows)} rows for {len(names)} images")
    for i, name in enumerate(names):
        t, v, w = rows[i] if rows else (i / rate_hz, 0.0, 0.0)
        yield frame(os.path.join(path, name), timestamp=t, v_trans=v, v_rot=w)


@dataclass
class Graph:
    """What a map holds, every page of GetMapGraph together."""

    experiences: List[slam_pb2.GraphExperience] = field(default_factory=list)
    links: List[slam_pb2.GraphLink] = field(default_factory=list)
    landmarks: List[slam_pb2.GraphLandmark] = field(default_factory=list)
    map_version: int = 0


class MapWatch:
    """A WatchMap call: iterating it yields MapEvents as the server sends them, and ends
    when close() is called (from any thread) or the server ends the call. A failure raises
    RatslamError."""

    def __init__(self, call):
        self._call = call
        self._closed = False

    def __iter__(self) -> Iterator[slam_pb2.MapEvent]:
        try:
            for event in self._call:
                yield event
        except grpc.RpcError as e:
            if not (self._closed and e.code() == grpc.StatusCode.CANCELLED):
                raise from_grpc(e) from None

    def close(self) -> None:
        self._closed = True
        self._call.cancel()

    def __enter__(self) -> "MapWatch":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Client:
    """A connection to a map server. Thread-safe, as gRPC channels are; close() it (or use
    `with`) when done."""

    def __init__(self, address: str = "127.0.0.1:50051", *, token: Optional[str] = None,
                 token_file: Optional[str] = None, tls: bool = False, ca_file: Optional[str] = None,
                 server_name: Optional[str] = None, timeout: Optional[float] = 60.0,
                 max_message_bytes: int = 16 << 20):
        """`tls`: verify the server against the system's CAs; `ca_file` (PEM) against that CA
        instead (and implies TLS); `server_name`: the name in the server's certificate when it
        is not the address's. `timeout`: seconds for each call but streams, exports and
        imports (None: none)."""
        if server_name and not (tls or ca_file):
            raise ValueError("server_name is the name in a TLS certificate: pass tls=True or ca_file too")
        if token_file is not None:
            with open(token_file) as f:
                token = f.read().strip()
        self._metadata = (("authorization", f"Bearer {token}"),) if token else ()
        self._timeout = timeout
        options = [("grpc.max_receive_message_length", max_message_bytes),
                   ("grpc.max_send_message_length", max_message_bytes)]
        if server_name:
            options.append(("grpc.ssl_target_name_override", server_name))
        if ca_file is not None or tls:
            roots = None
            if ca_file is not None:
                with open(ca_file, "rb") as f:
                    roots = f.read()
            self._channel = grpc.secure_channel(address, grpc.ssl_channel_credentials(root_certificates=roots),
                                                options=options)
        else:
            self._channel = grpc.insecure_channel(address, options=options)
        self._maps = slam_pb2_grpc.MapServiceStub(self._channel)
        self._slam = slam_pb2_grpc.SlamServiceStub(self._channel)

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _call(self, method, request, timeout: Optional[float] = None):
        try:
            return method(request, metadata=self._metadata, timeout=timeout or self._timeout)
        except grpc.RpcError as e:
            raise from_grpc(e) from None

    # ------------------------------------------------------------------ maps
    def create_map(self, name: str, options: Optional[options_pb2.RatSlamOptions] = None) -> slam_pb2.MapInfo:
        """A new map, with `options` merged over the server's defaults."""
        request = slam_pb2.CreateMapRequest(map=name)
        if options is not None:
            request.options.CopyFrom(options)
        return self._call(self._maps.CreateMap, request)

    def list_maps(self) -> List[slam_pb2.MapInfo]:
        """Every map, in name order."""
        maps, token = [], ""
        while True:
            page = self._call(self._maps.ListMaps, slam_pb2.ListMapsRequest(page_size=1000, page_token=token))
            maps.extend(page.maps)
            token = page.next_page_token
            if not token:
                return maps

    def get_map(self, name: str) -> slam_pb2.MapInfo:
        return self._call(self._maps.GetMap, slam_pb2.GetMapRequest(map=name))

    def delete_map(self, name: str) -> None:
        self._call(self._maps.DeleteMap, slam_pb2.DeleteMapRequest(map=name))

    def stats(self, name: str) -> slam_pb2.MapStats:
        """The map's size and statistics (GetMapStats)."""
        return self._call(self._maps.GetMapStats, slam_pb2.GetMapStatsRequest(map=name))

    def export_map(self, name: str, path: Union[str, os.PathLike]) -> str:
        """Writes the map as a map database file at `path`, never over a file that is there
        (FileExistsError), and returns the server's SHA-256 of it, checked on arrival."""
        path = os.fspath(path)
        if os.path.exists(path):
            raise FileExistsError(f"{path} exists; export writes no file over another")
        folder = os.path.dirname(path) or "."
        descriptor, partial = tempfile.mkstemp(prefix=".ratslam-export-", dir=folder)
        digest, sent = hashlib.sha256(), b""
        chunks = self._maps.ExportMap(slam_pb2.ExportMapRequest(map=name), metadata=self._metadata)
        try:
            with os.fdopen(descriptor, "wb") as out:
                for chunk in chunks:
                    out.write(chunk.data)
                    digest.update(chunk.data)
                    if chunk.sha256:
                        sent = chunk.sha256
            if sent and sent != digest.digest():
                raise RatslamError(grpc.StatusCode.DATA_LOSS, "the export arrived damaged (its SHA-256 differs)")
            os.link(partial, path)  # fails if a file appeared at `path` meanwhile
        except grpc.RpcError as e:
            raise from_grpc(e) from None
        finally:
            chunks.cancel()
            os.unlink(partial)
        return digest.hexdigest()

    def import_map(self, path: Union[str, os.PathLike], name: str = "", replace: bool = False) -> slam_pb2.MapInfo:
        """Uploads a map database file (an export) as `name` (empty: its name in the file)."""
        with open(path, "rb") as f:
            data = f.read()
        header = slam_pb2.ImportMapRequest.Header(map=name, replace=replace, sha256=hashlib.sha256(data).digest())

        def requests():
            yield slam_pb2.ImportMapRequest(header=header)
            for at in range(0, len(data), _CHUNK):
                yield slam_pb2.ImportMapRequest(chunk=data[at:at + _CHUNK])

        try:
            return self._maps.ImportMap(requests(), metadata=self._metadata)
        except grpc.RpcError as e:
            raise from_grpc(e) from None

    def graph(self, name: str, page_size: int = 5000) -> Graph:
        """The map's experiences, links and landmarks, every page."""
        graph, token = Graph(), ""
        while True:
            page = self._call(self._maps.GetMapGraph,
                              slam_pb2.GetMapGraphRequest(map=name, page_size=page_size, page_token=token))
            graph.experiences.extend(page.experiences)
            graph.links.extend(page.links)
            graph.landmarks.extend(page.landmarks)
            graph.map_version = page.map_version
            token = page.next_page_token
            if not token:
                return graph

    def watch(self, name: str) -> "MapWatch":
        """The map's changes as they happen (the first a resync): iterate it for MapEvents
        until close(), which may come from another thread, or the end of a with block."""
        return MapWatch(self._maps.WatchMap(slam_pb2.WatchMapRequest(map=name), metadata=self._metadata))

    def metrics(self) -> str:
        """The server's metrics in Prometheus's text format (docs/operations.md)."""
        return self._call(self._maps.GetMetrics, slam_pb2.GetMetricsRequest()).text

    # ------------------------------------------------------------------ frames
    def localize(self, name: str, picture, *, previous: Sequence = (), travelled: Sequence[float] = (),
                 max_candidates: int = 0) -> slam_pb2.LocalizeResponse:
        """Where one picture (as image() takes it) was taken on the map; `previous` frames
        (oldest first) with the metres `travelled` from each to the next make it a sequence."""
        if len(previous) != len(travelled):
            raise ValueError("previous and travelled need one entry each per earlier frame")
        request = slam_pb2.LocalizeRequest(map=name, image=image(picture), max_candidates=max_candidates)
        for p, metres in zip(previous, travelled):
            request.previous.add(image=image(p), travelled_m=metres)
        return self._call(self._maps.Localize, request)

    def stream(self, name: str, frames: Iterable[slam_pb2.Frame], *, mode: str = "mapping",
               client_name: str = "ratslam-python", resume: bool = False,
               create_if_missing: bool = False) -> Iterator[slam_pb2.PoseUpdate]:
        """Opens a session on map `name` and streams `frames` (Frame messages: frame(),
        folder_frames()), yielding each frame's PoseUpdate as it comes back. Frames without
        a seq are numbered on from the last. `resume` continues this client_name's latest
        session. A refused open or a session the server ends raises RatslamError, and an
        exception `frames` raises (it is read on a gRPC thread) is raised here. The session
        ends cleanly once `frames` is exhausted and every reply read; leaving the loop early
        cancels it (the server keeps what it answered; resume=True continues from there)."""
        if mode not in MODES:
            raise ValueError(f"mode is one of {sorted(MODES)}, not {mode!r}")
        open_session = slam_pb2.OpenSession(map=name, mode=MODES[mode], client_name=client_name, resume=resume,
                                            create_if_missing=create_if_missing)

        failed = []  # what `frames` raised: gRPC pulls requests on a thread of its own

        def requests():
            yield slam_pb2.StreamRequest(open=open_session)
            seq = 0
            try:
                for f in frames:
                    request = slam_pb2.StreamRequest(frame=f)  # a copy: the caller's frame keeps its seq
                    if not request.frame.seq:
                        request.frame.seq = seq + 1
                    seq = request.frame.seq
                    yield request
            except Exception as e:  # ends the stream; raised to the caller below
                failed.append(e)
                replies.cancel()

        replies = self._slam.Stream(requests(), metadata=self._metadata)
        try:
            for reply in replies:
                if reply.HasField("pose"):
                    yield reply.pose
        except grpc.RpcError as e:
            if failed:
                raise failed[0] from None
            raise from_grpc(e) from None
        finally:
            replies.cancel()
        if failed:
            raise failed[0]
