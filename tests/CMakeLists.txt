find_package(GTest REQUIRED)
include(GoogleTest)

# One test executable (linking against LibTorch is slow on 2 cores); ctest still gets one entry
# per test through gtest_discover_tests.
add_executable(fusiondepth_tests
  main.cpp
  test_utils.cpp
  core/core_test.cpp
  config/config_test.cpp
  geometry/geometry_test.cpp
  io/io_test.cpp
  data/kitti_odometry_test.cpp
  data/loader_test.cpp
  data/velodyne_test.cpp
  data/synthetic_test.cpp
  nets/nets_test.cpp
  losses/photometric_test.cpp
  losses/fusion_loss_test.cpp
  train/train_test.cpp
  train/mvs_test.cpp
  train/loop_test.cpp
  nets/cas_mvsnet_test.cpp
  nets/export_test.cpp
  nets/layers_test.cpp
  eval/metrics_test.cpp
  eval/sparsification_test.cpp
  eval/stream_test.cpp
  fusion/fusion_test.cpp
  fusion/filter_property_test.cpp
  fusion/spread_test.cpp
  fusion/moving_car_test.cpp
  device/device_test.cpp
)
target_include_directories(fusiondepth_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(fusiondepth_tests PRIVATE fusiondepth GTest::gtest ${OpenCV_LIBS} Threads::Threads)
# -fPIC (not -fPIE) so the library's precompiled header can be reused.
target_compile_options(fusiondepth_tests PRIVATE -fPIC)
if(FD_USE_PCH)
  target_precompile_headers(fusiondepth_tests REUSE_FROM fusiondepth)
endif()
fd_link_allocator(fusiondepth_tests)
gtest_discover_tests(fusiondepth_tests DISCOVERY_MODE PRE_TEST DISCOVERY_TIMEOUT 120
                     PROPERTIES ENVIRONMENT "FD_SOURCE_DIR=${PROJECT_SOURCE_DIR}")

# The command line, end to end: synthetic data -> evaluate, and bad input -> one-line errors.
add_test(NAME cli.make_synthetic_evaluate
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.sh $<TARGET_FILE:fusiondepth_cli>
                 ${CMAKE_CURRENT_BINARY_DIR}/cli_work)
# Reliability: malformed input of every kind -> one-line errors; SIGKILL/SIGTERM/full disk during
# training -> exact resume and errors naming the file.
add_test(NAME cli.bad_input
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/bad_input_test.sh $<TARGET_FILE:fusiondepth_cli>
                 ${CMAKE_CURRENT_BINARY_DIR}/bad_input_work ${PROJECT_SOURCE_DIR})
# The program with fault injection (support/fault_injection.h), for the crash tests only.
add_executable(fusiondepth_fault_cli support/fault_cli_main.cpp support/fault_injection.cpp
                                     $<TARGET_OBJECTS:fusiondepth_cli_objects>)
target_link_libraries(fusiondepth_fault_cli PRIVATE fusiondepth CLI11::CLI11)
target_compile_options(fusiondepth_fault_cli PRIVATE -fPIC)
if(FD_USE_PCH)
  target_precompile_headers(fusiondepth_fault_cli REUSE_FROM fusiondepth)
endif()
fd_link_allocator(fusiondepth_fault_cli)
add_test(NAME cli.faults
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/fault_test.sh $<TARGET_FILE:fusiondepth_fault_cli>
                 ${CMAKE_CURRENT_BINARY_DIR}/fault_work ${PROJECT_SOURCE_DIR})
# Export, streaming inference on folders, sequences and video, point clouds.
add_test(NAME cli.product
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/product_test.sh $<TARGET_FILE:fusiondepth_cli>
                 ${CMAKE_CURRENT_BINARY_DIR}/product_work ${PROJECT_SOURCE_DIR})
# The KITTI recipe of docs/kitti.md run verbatim on a tiny benchmark in KITTI's layout (PoseNet
# through fusion, the scaling of every row, out_dir safety).
add_test(NAME cli.kitti_dry_run
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/kitti_dry_run_test.sh $<TARGET_FILE:fusiondepth_cli>
                 ${CMAKE_CURRENT_BINARY_DIR}/kitti_work ${PROJECT_SOURCE_DIR})
# The main job at tiny scale, as the README gives it: scripts/demo.sh --quick (into the build tree).
add_test(NAME cli.demo_quick
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/demo_test.sh $<TARGET_FILE:fusiondepth_cli>
                 ${CMAKE_CURRENT_BINARY_DIR}/demo_work ${PROJECT_SOURCE_DIR})
# Every command of the README's and docs/'s sh blocks, run as written (or named where it runs).
add_test(NAME cli.doc_commands
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/doc_commands_test.sh $<TARGET_FILE:fusiondepth_cli>
                 ${CMAKE_CURRENT_BINARY_DIR}/doc_commands_work ${PROJECT_SOURCE_DIR})
set_tests_properties(cli.doc_commands PROPERTIES TIMEOUT 600)
# COST: start these first, they are the longest.
set_tests_properties(cli.bad_input cli.faults cli.product cli.kitti_dry_run PROPERTIES TIMEOUT 600 COST 1000)
set_tests_properties(cli.demo_quick PROPERTIES TIMEOUT 1500 COST 2000)
set_tests_properties(cli.product PROPERTIES FIXTURES_SETUP product_models)

# Library use: the examples/ project finds the package from the install tree (all three examples)
# and the build tree (one), and predicts and fuses depth through fd::DepthEstimator with the models
# cli.product trained (a ctest fixture).
set(product_work ${CMAKE_CURRENT_BINARY_DIR}/product_work)
set(seq09 ${product_work}/data/sequences/09)
foreach(route install build)
  if(route STREQUAL "install")
    set(targets "estimate_depth|fuse_three_frames|folder_to_ply")
  else()
    set(targets "fuse_three_frames")
  endif()
  add_test(NAME package.example_${route}
           COMMAND ${CMAKE_COMMAND} -DROUTE=${route} -DBUILD_DIR=${PROJECT_BINARY_DIR}
                   -DSOURCE_DIR=${PROJECT_SOURCE_DIR}/examples "-DTARGETS=${targets}"
                   "-DRUN_estimate_depth=${product_work}/mono|${seq09}/image_2/000003.png|depth_000003.png"
                   "-DEXPECT_estimate_depth=median depth [0-9.]+ m, median relative uncertainty [0-9.]+ -> depth_000003.png"
                   "-DRUN_fuse_three_frames=${product_work}/mono/config.yaml|${product_work}/mono/last.pt|${product_work}/mvs/last.pt|${seq09}"
                   "-DEXPECT_fuse_three_frames=fused median .*abs_rel mono"
                   # The poses file is camera 0's: the example takes it as the camera's (6 cm apart).
                   # Two training steps make no consistent MVSNet: the check is opened up.
                   "-DRUN_folder_to_ply=${product_work}/mono|${product_work}/mvs/last.pt|${seq09}/image_2|${product_work}/data/poses/09.txt|74.24|74.24|64|32|cloud.ply|fusion.consistency.max_reprojection_error=1000|fusion.consistency.max_relative_depth_error=10"
                   "-DEXPECT_folder_to_ply=000002.png: [0-9]+ refined points.*000005.png: [0-9]+ refined points.*[1-9][0-9]* points -> cloud.ply"
                   -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/package_${route}
                   -DGENERATOR=${CMAKE_GENERATOR}
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/package_test.cmake)
  set_tests_properties(package.example_${route} PROPERTIES TIMEOUT 900 FIXTURES_REQUIRED product_models)
endforeach()

# Includes point only downward through the layers, and no source file is over 800 lines.
add_test(NAME layout.layers COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/layering/check_layers.py ${PROJECT_SOURCE_DIR})

# Data-parallel training: two processes on loopback (c10d / Gloo).
add_executable(dist_worker train/dist_worker.cpp support/fault_injection.cpp)
target_link_libraries(dist_worker PRIVATE fusiondepth)
target_compile_options(dist_worker PRIVATE -fPIC)
if(FD_USE_PCH)
  target_precompile_headers(dist_worker REUSE_FROM fusiondepth)
endif()
add_test(NAME dist.data_parallel
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/dist_test.sh $<TARGET_FILE:dist_worker>
                 $<TARGET_FILE:fusiondepth_cli> ${CMAKE_CURRENT_BINARY_DIR}/dist_work ${PROJECT_SOURCE_DIR})
set_tests_properties(dist.data_parallel PROPERTIES TIMEOUT 600 COST 900)

# The fuzz corpus (seeds and every crash found by scripts/fuzz.sh) replayed through the parsers.
add_executable(fusiondepth_fuzz_replay ${PROJECT_SOURCE_DIR}/fuzz/fuzz_parsers.cpp
                                       ${PROJECT_SOURCE_DIR}/fuzz/replay_main.cpp)
target_link_libraries(fusiondepth_fuzz_replay PRIVATE fusiondepth)
target_compile_options(fusiondepth_fuzz_replay PRIVATE -fPIC)
if(FD_USE_PCH)
  target_precompile_headers(fusiondepth_fuzz_replay REUSE_FROM fusiondepth)
endif()
foreach(target calib poses times pfm npy png dtu_cam dtu_pair state_dict config)
  add_test(NAME fuzz.replay_${target}
           COMMAND fusiondepth_fuzz_replay ${PROJECT_SOURCE_DIR}/fuzz/corpus/${target})
  set_tests_properties(fuzz.replay_${target} PROPERTIES ENVIRONMENT "FD_FUZZ_TARGET=${target}")
endforeach()
