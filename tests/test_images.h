// Pictures read from files for the tests on real images: decoded by OpenCV, which the core
// does not link. Only the test binaries that read pictures link this (ratslam_test_images).
#ifndef RATSLAM_TESTS_TEST_IMAGES_H_
#define RATSLAM_TESTS_TEST_IMAGES_H_

#include <string>

#include "core/types.h"
#include "tests/test_util.h"

namespace ratslam::testing {

// Loads a picture with OpenCV as grey (kGray8) or as BGR (kBgr8). Fails the test if it
// cannot be read.
OwnedImage LoadImage(const std::string& path, PixelFormat format);

}  // namespace ratslam::testing

#endif  // RATSLAM_TESTS_TEST_IMAGES_H_
