# Programs outside FusionDepth that use it as a library, through fd::DepthEstimator
# (fusiondepth/api/depth_estimator.h). Configure against an install prefix or a build folder:
#   cmake -S examples -B build-examples -DCMAKE_PREFIX_PATH=<install prefix>
#   cmake -S examples -B build-examples -DFusionDepth_DIR=<FusionDepth build folder>
#   cmake --build build-examples
cmake_minimum_required(VERSION 3.18)
project(fusiondepth_examples LANGUAGES CXX)
find_package(FusionDepth REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)

# The DepthNet alone: depth and uncertainty of one image.
add_executable(estimate_depth estimate_depth/main.cpp)
target_link_libraries(estimate_depth PRIVATE fusiondepth::fusiondepth ${OpenCV_LIBS})

# Fusion: frame 1 of a KITTI-layout sequence refined with the MVS observations of frames 0 and 2.
add_executable(fuse_three_frames fuse_three_frames/main.cpp)
target_link_libraries(fuse_three_frames PRIVATE fusiondepth::fusiondepth)

# A folder of your own frames and their poses, read with OpenCV, fused into one PLY point cloud.
add_executable(folder_to_ply folder_to_ply/main.cpp)
target_link_libraries(folder_to_ply PRIVATE fusiondepth::fusiondepth ${OpenCV_LIBS})
