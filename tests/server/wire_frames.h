// A stored test frame as the wire carries it (raw GRAY8 with its odometry).
#ifndef RATSLAM_TESTS_SERVER_WIRE_FRAMES_H_
#define RATSLAM_TESTS_SERVER_WIRE_FRAMES_H_

#include <cstdint>

#include "ratslam/v1/slam.pb.h"
#include "tests/storage/store_test_util.h"

namespace ratslam::server::testing {

inline v1::Frame WireFrame(uint64_t seq, const storage::testing::StoredFrame& f) {
  v1::Frame frame;
  frame.set_seq(seq);
  frame.set_timestamp(f.timestamp);
  frame.mutable_image()->set_encoding(v1::Image::ENCODING_GRAY8);
  frame.mutable_image()->set_width(static_cast<uint32_t>(f.width));
  frame.mutable_image()->set_height(static_cast<uint32_t>(f.height));
  frame.mutable_image()->set_data(f.pixels.data(), f.pixels.size());
  frame.mutable_odometry()->set_v_trans(f.odometry.v_trans);
  frame.mutable_odometry()->set_v_rot(f.odometry.v_rot);
  return frame;
}

}  // namespace ratslam::server::testing

#endif  // RATSLAM_TESTS_SERVER_WIRE_FRAMES_H_
