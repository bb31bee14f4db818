# A project outside FusionDepth that uses it as a library: configure with
#   cmake -S examples/fuse_three_frames -B build-example -DCMAKE_PREFIX_PATH=<install prefix>
# (or -DFusionDepth_DIR=<FusionDepth build folder>), then build and run
#   build-example/fuse_three_frames CONFIG DEPTH_CKPT MVS_CKPT SEQUENCE_DIR
cmake_minimum_required(VERSION 3.18)
project(fuse_three_frames LANGUAGES CXX)
find_package(FusionDepth REQUIRED)
add_executable(fuse_three_frames main.cpp)
target_link_libraries(fuse_three_frames PRIVATE fusiondepth::fusiondepth)
