// How the process's allocator treats the buffers that frames travel in.
//
// A frame is one large allocation (a 640x480 GRAY8 image is 300 KB, a KITTI frame 460
// KB), made and freed at frame rate: by gRPC when it parses a request or serialises one,
// by the map worker when it is done with it. glibc's malloc adapts to such blocks badly:
// once it has freed one mmapped 300 KB block it serves blocks of that size from the heap,
// but it hands the heap's free top back to the kernel whenever that exceeds twice the
// block. With several frames in flight (a pipelined client) their frees leave more than
// that at the top, so it is returned, and the next frames fault every page back in, and
// pipelined streams ran far slower than lock step (docs/performance.md has the figures).
#ifndef RATSLAM_COMMON_FRAME_MEMORY_H_
#define RATSLAM_COMMON_FRAME_MEMORY_H_

namespace ratslam {

// Fixes glibc's thresholds where its own rule would take them for the largest frames
// (blocks under 32 MiB come from the heap; up to 64 MiB of free heap is kept), so freed
// frame buffers are reused instead of returned and faulted in again. The process keeps
// the memory its peak load needed. Idempotent; false where the allocator is not glibc's
// (a sanitizer's, for one) and nothing changed. The server calls it when it starts; call
// it first thing in a program that streams large frames.
bool KeepFrameMemory();

}  // namespace ratslam

#endif  // RATSLAM_COMMON_FRAME_MEMORY_H_
