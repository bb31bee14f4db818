cmake_minimum_required(VERSION 3.18)
project(FusionDepth VERSION 0.1.0 LANGUAGES CXX)

option(FD_BUILD_TESTS "Build the GoogleTest suites" ON)
option(FD_BUILD_BENCH "Build the benchmarks under bench/" ON)
option(FD_USE_PCH "Precompile <torch/torch.h> (much faster builds on few cores)" ON)
# Installed binaries find LibTorch where they were linked against it (e.g. an upstream LibTorch).
set(CMAKE_INSTALL_RPATH_USE_LINK_PATH ON)
option(FD_USE_TCMALLOC "Link tcmalloc_minimal into the executables" ON)
# Multi-GPU training on c10d's ProcessGroupNCCL where LibTorch has it (an upstream CUDA LibTorch
# defines USE_C10D_NCCL; nccl.h must be on the include path). OFF: Gloo for every device.
option(FD_USE_NCCL "Use ProcessGroupNCCL for CUDA training where LibTorch provides it" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(FusionDepthHelpers)

find_package(Torch REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
find_package(yaml-cpp REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)
if(FD_USE_TCMALLOC)
  find_library(FD_TCMALLOC_LIBRARY NAMES tcmalloc_minimal REQUIRED)
endif()

# ---------------------------------------------------------------------------------------------
# Library
set(FD_SOURCES
  src/core/check.cpp
  src/core/progress.cpp
  src/core/runtime.cpp
  src/core/signals.cpp
  src/config/config.cpp
  src/api/depth_estimator.cpp
  src/data/options.cpp
  src/nets/options.cpp
  src/train/options.cpp
  src/eval/options.cpp
  src/geometry/camera.cpp
  src/geometry/se3.cpp
  src/geometry/projection.cpp
  src/geometry/voxel_grid.cpp
  src/geometry/rigid.cpp
  src/io/image.cpp
  src/io/json.cpp
  src/io/plot.cpp
  src/io/preview.cpp
  src/io/npy.cpp
  src/io/pfm.cpp
  src/io/colormap.cpp
  src/io/ply.cpp
  src/io/point_render.cpp
  src/io/state_dict.cpp
  src/io/text.cpp
  src/io/video.cpp
  src/data/sample.cpp
  src/data/frame_source.cpp
  src/data/kitti_odometry.cpp
  src/data/velodyne.cpp
  src/data/loader.cpp
  src/data/augment.cpp
  src/data/dtu.cpp
  src/data/synthetic.cpp
  src/data/synthetic_scene.cpp
  src/data/scene/noise.cpp
  src/data/scene/materials.cpp
  src/data/scene/ray_caster.cpp
  src/data/scene/presets.cpp
  src/nets/layers.cpp
  src/nets/resnet.cpp
  src/nets/depth_net.cpp
  src/nets/pose_net.cpp
  src/nets/cas_mvsnet.cpp
  src/nets/cost_volume_cpu.cpp
  src/nets/export.cpp
  src/losses/photometric.cpp
  src/losses/photometric_cpu.cpp
  src/losses/mvs_loss.cpp
  src/losses/fusion_loss.cpp
  src/train/adam.cpp
  src/train/checkpoint.cpp
  src/train/distributed.cpp
  src/train/learning_curve.cpp
  src/train/loop.cpp
  src/train/mono_trainer.cpp
  src/train/mvs_trainer.cpp
  src/train/fusion_trainer.cpp
  src/fusion/options.cpp
  src/fusion/depth_filter.cpp
  src/fusion/consistency.cpp
  src/fusion/fusion.cpp
  src/eval/metrics.cpp
  src/eval/mono_eval.cpp
  src/eval/mvs_eval.cpp
  src/eval/groups.cpp
  src/eval/evaluate.cpp
  src/eval/sparsification.cpp
  src/eval/depth_stream.cpp
  src/eval/fuser.cpp
  src/eval/fusion_eval.cpp
  src/eval/stream_infer.cpp
)
add_library(fusiondepth SHARED ${FD_SOURCES})
add_library(fusiondepth::fusiondepth ALIAS fusiondepth)
target_compile_features(fusiondepth PUBLIC cxx_std_17)
set_target_properties(fusiondepth PROPERTIES CXX_EXTENSIONS OFF EXPORT_NAME fusiondepth DEFINE_SYMBOL ""
                                             VERSION ${PROJECT_VERSION} SOVERSION 0)
target_include_directories(fusiondepth PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
# Torch's imported targets carry absolute include paths and flags; link them publicly because the
# public headers use torch::Tensor.
target_link_libraries(fusiondepth
  PUBLIC ${TORCH_LIBRARIES} nlohmann_json::nlohmann_json
  PRIVATE ${OpenCV_LIBS} yaml-cpp Threads::Threads)
target_compile_options(fusiondepth PRIVATE -Wall -Wextra -Wno-unused-parameter)
if(NOT FD_USE_NCCL)
  target_compile_definitions(fusiondepth PRIVATE FD_NO_NCCL)
elseif(TARGET torch_cuda)
  # A CUDA LibTorch: ProcessGroupNCCL needs nccl.h, which neither LibTorch nor the CUDA toolkit
  # ships (libnccl-dev, NVIDIA's NCCL download, or the nvidia-nccl wheel's include/).
  find_path(FD_NCCL_INCLUDE_DIR nccl.h HINTS ENV NCCL_ROOT ENV NCCL_HOME ENV NCCL_INCLUDE_DIR
            ${CUDAToolkit_INCLUDE_DIRS} ${CUDA_TOOLKIT_ROOT_DIR} PATH_SUFFIXES include)
  if(FD_NCCL_INCLUDE_DIR)
    target_include_directories(fusiondepth PRIVATE ${FD_NCCL_INCLUDE_DIR})
    message(STATUS "FusionDepth: multi-GPU training on ProcessGroupNCCL (nccl.h in ${FD_NCCL_INCLUDE_DIR})")
  else()
    message(STATUS "FusionDepth: nccl.h not found (set NCCL_ROOT to NCCL's folder): multi-GPU training "
                   "will use Gloo through host memory")
  endif()
endif()
if(FD_USE_PCH)
  target_precompile_headers(fusiondepth PRIVATE <torch/torch.h>)
endif()
# The fused Adam update vectorises its square root only without errno semantics, and its copies
# per instruction set agree bitwise only without FMA contraction (flags that differ from the
# precompiled header's, so this file does without it).
set_source_files_properties(src/train/adam.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno;-ffp-contract=off"
                                                          SKIP_PRECOMPILE_HEADERS ON)

# ---------------------------------------------------------------------------------------------
# Program
# The subcommands as objects: the program, and the test build with fault injection (tests/).
add_library(fusiondepth_cli_objects OBJECT
  apps/fusiondepth.cpp
  apps/cmd_make_synthetic.cpp
  apps/cmd_velodyne_to_depth.cpp
  apps/cmd_evaluate.cpp
  apps/cmd_train.cpp
  apps/cmd_infer.cpp
  apps/cmd_export.cpp
  apps/cmd_config.cpp
  apps/cmd_report.cpp
)
target_link_libraries(fusiondepth_cli_objects PRIVATE fusiondepth CLI11::CLI11)
# -fPIC (not -fPIE) so the library's precompiled header can be reused.
target_compile_options(fusiondepth_cli_objects PRIVATE -fPIC)
if(FD_USE_PCH)
  target_precompile_headers(fusiondepth_cli_objects REUSE_FROM fusiondepth)
endif()
add_executable(fusiondepth_cli apps/main.cpp $<TARGET_OBJECTS:fusiondepth_cli_objects>)
set_target_properties(fusiondepth_cli PROPERTIES OUTPUT_NAME fusiondepth
                      INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
target_link_libraries(fusiondepth_cli PRIVATE fusiondepth CLI11::CLI11)
# -fPIC (not -fPIE) so the library's precompiled header can be reused.
target_compile_options(fusiondepth_cli PRIVATE -fPIC)
if(FD_USE_PCH)
  target_precompile_headers(fusiondepth_cli REUSE_FROM fusiondepth)
endif()
fd_link_allocator(fusiondepth_cli)

# ---------------------------------------------------------------------------------------------
# Install + package config (install tree and build tree)
install(TARGETS fusiondepth fusiondepth_cli EXPORT FusionDepthTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/fusiondepth DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
set(FD_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/FusionDepth)
install(EXPORT FusionDepthTargets NAMESPACE fusiondepth:: DESTINATION ${FD_CMAKE_DIR})
configure_package_config_file(cmake/FusionDepthConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/FusionDepthConfig.cmake INSTALL_DESTINATION ${FD_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/FusionDepthConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/FusionDepthConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/FusionDepthConfigVersion.cmake
        DESTINATION ${FD_CMAKE_DIR})
export(EXPORT FusionDepthTargets NAMESPACE fusiondepth::
       FILE ${CMAKE_CURRENT_BINARY_DIR}/FusionDepthTargets.cmake)

# ---------------------------------------------------------------------------------------------
if(FD_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(FD_BUILD_BENCH)
  add_subdirectory(bench)
endif()
