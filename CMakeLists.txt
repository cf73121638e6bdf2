cmake_minimum_required(VERSION 3.25)
project(trajrobust VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# Baseline x86-64 only: SIMD kernels are compiled per ISA under target
# attributes in kernels/ and picked at run time, never by a global -m flag.
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")
add_compile_options(-Wall -Wextra -Wpedantic -Wno-missing-field-initializers)

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

option(TRAJROBUST_WITH_TORCH "Build the libtorch library: training and the --backend torch reference" ON)
option(TRAJROBUST_BUILD_TESTS "Build the tests (they need TRAJROBUST_WITH_TORCH)" ON)
option(TRAJROBUST_BUILD_BENCH "Build the benchmarks (they need TRAJROBUST_WITH_TORCH)" ON)
# The fuzz build (make -f Makefile.ci fuzz; docs/reliability.md): clang, everything
# instrumented for libFuzzer with ASan and UBSan, target trajrobust_fuzz.
option(TRAJROBUST_FUZZ "Build the libFuzzer targets (clang; no libtorch)" OFF)
if(TRAJROBUST_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "TRAJROBUST_FUZZ needs clang (CXX=clang++)")
  endif()
  set(TRAJROBUST_WITH_TORCH OFF)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g
                      -DFUZZING_BUILD_MODE_UNSAFE_FOR_PRODUCTION)
  add_link_options(-fsanitize=address,undefined)
endif()

# The sanitizer builds (make -f Makefile.ci test-asan / test-tsan; docs/reliability.md):
# "address" is ASan with UBSan, any UB report fatal; "thread" is TSan. Only this
# project's code is instrumented: libtorch, TBB and OpenBLAS come from Debian as they are.
# They compile at -O1: quicker to build, and reports that follow the source.
set(TRAJROBUST_SANITIZE "" CACHE STRING "Instrument the build: address (ASan+UBSan) or thread (TSan)")
if(TRAJROBUST_SANITIZE MATCHES "^(address|thread)$")
  set(CMAKE_CXX_FLAGS_RELEASE "-O1 -DNDEBUG")
endif()
if(TRAJROBUST_SANITIZE STREQUAL "address")
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g1)
  add_link_options(-fsanitize=address,undefined)
elseif(TRAJROBUST_SANITIZE STREQUAL "thread")
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer -g1)
  add_link_options(-fsanitize=thread)
elseif(NOT TRAJROBUST_SANITIZE STREQUAL "")
  message(FATAL_ERROR "TRAJROBUST_SANITIZE is address, thread or empty, not '${TRAJROBUST_SANITIZE}'")
endif()
# OFF leaves the libtorch training code (src/train/) and its tests
# (tests/test_inference.cpp, tests/test_training.cpp) uninstrumented: CI's ASan run leaves those tests out,
# and their torch-heavy sources are most of the instrumented build's time.
option(TRAJROBUST_SANITIZE_TRAINING "Instrument the training code too in a sanitizer build" ON)

find_package(Threads REQUIRED)
find_package(ZLIB REQUIRED)
find_package(TBB REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(embree 3.13 REQUIRED)
find_package(LibXml2 REQUIRED)
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
# OpenCV's component -dev packages (core, imgproc) ship no CMake config (that
# comes with the whole libopencv-dev), so find them directly.
find_path(OpenCV_INCLUDE_DIRS opencv2/imgproc.hpp PATH_SUFFIXES opencv4 REQUIRED)
find_library(OPENCV_CORE_LIB opencv_core REQUIRED)
find_library(OPENCV_IMGPROC_LIB opencv_imgproc REQUIRED)

# The core, in the order data flows: kernels, shards, batches, perturbations,
# model inputs, the engine's models, metrics, reducer, sweep, the study, and
# the data sources. It links no libtorch.
file(GLOB TRAJROBUST_CORE_SOURCES CONFIGURE_DEPENDS
  ${CMAKE_SOURCE_DIR}/src/common/*.cpp
  ${CMAKE_SOURCE_DIR}/kernels/*.cpp
  ${CMAKE_SOURCE_DIR}/src/shard/*.cpp
  ${CMAKE_SOURCE_DIR}/src/batch/*.cpp
  ${CMAKE_SOURCE_DIR}/src/perturb/*.cpp
  ${CMAKE_SOURCE_DIR}/src/inputs/*.cpp
  ${CMAKE_SOURCE_DIR}/src/models/*.cpp
  ${CMAKE_SOURCE_DIR}/src/metrics/*.cpp
  ${CMAKE_SOURCE_DIR}/src/reducer/*.cpp
  ${CMAKE_SOURCE_DIR}/src/sweep/*.cpp
  ${CMAKE_SOURCE_DIR}/src/cluster/*.cpp
  ${CMAKE_SOURCE_DIR}/src/export/*.cpp
  ${CMAKE_SOURCE_DIR}/src/score/*.cpp
  ${CMAKE_SOURCE_DIR}/src/external/*.cpp
  ${CMAKE_SOURCE_DIR}/src/study/*.cpp
  ${CMAKE_SOURCE_DIR}/datasets/synthetic/*.cpp
  ${CMAKE_SOURCE_DIR}/datasets/womd/*.cpp
  ${CMAKE_SOURCE_DIR}/datasets/sumo/*.cpp)
add_library(trajrobust_core STATIC ${TRAJROBUST_CORE_SOURCES})
target_include_directories(trajrobust_core PUBLIC ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR})
target_include_directories(trajrobust_core PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(trajrobust_core
  PUBLIC Threads::Threads TBB::tbb nlohmann_json::nlohmann_json Eigen3::Eigen
  PRIVATE embree LibXml2::LibXml2 ZLIB::ZLIB OpenSSL::Crypto ${OPENCV_IMGPROC_LIB} ${OPENCV_CORE_LIB})
target_compile_definitions(trajrobust_core PUBLIC TRAJROBUST_VERSION="${PROJECT_VERSION}")
# The last place data_dir() looks for models/ and tools/ (include/trajrobust/data_dir.h):
# a build-tree binary uses its source tree; an installed one, share/trajrobust beside it.
set_source_files_properties(${CMAKE_SOURCE_DIR}/src/common/data_dir.cpp PROPERTIES
  COMPILE_DEFINITIONS TRAJROBUST_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

# Training and the torch reference backend, on libtorch; it registers itself
# into the core's hooks (include/trajrobust/torch_hooks.h).
if(TRAJROBUST_WITH_TORCH)
  find_package(Torch REQUIRED)
  file(GLOB TRAJROBUST_TRAIN_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/train/*.cpp)
  add_library(trajrobust_train STATIC ${TRAJROBUST_TRAIN_SOURCES})
  if(TRAJROBUST_SANITIZE AND NOT TRAJROBUST_SANITIZE_TRAINING)
    set_source_files_properties(${TRAJROBUST_TRAIN_SOURCES} ${CMAKE_SOURCE_DIR}/tests/test_inference.cpp
      ${CMAKE_SOURCE_DIR}/tests/test_training.cpp PROPERTIES COMPILE_OPTIONS -fno-sanitize=all)
  endif()
  # oneDNN (libdnnl-dev; libtorch links it too): the LSTM's and MultiPath++'s
  # Linear products in training (src/train/sgemm.h), and the benchmarks' int8 convolution peer. Its
  # Debian build threads with OpenMP.
  find_library(DNNL_LIBRARY dnnl REQUIRED)
  find_package(OpenMP REQUIRED)
  target_link_libraries(trajrobust_train PUBLIC trajrobust_core ${TORCH_LIBRARIES} PRIVATE ${DNNL_LIBRARY} OpenMP::OpenMP_CXX)
  target_compile_definitions(trajrobust_train PUBLIC TRAJROBUST_WITH_TORCH=1)
  set(TRAJROBUST_LIBS trajrobust_train)
else()
  set(TRAJROBUST_LIBS trajrobust_core)
endif()

file(GLOB TRAJROBUST_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/cli/*.cpp)
add_executable(trajrobust_cli ${TRAJROBUST_CLI_SOURCES})
set_target_properties(trajrobust_cli PROPERTIES OUTPUT_NAME trajrobust)
target_link_libraries(trajrobust_cli PRIVATE ${TRAJROBUST_LIBS})

# MPI (docs/distributed.md): with Open MPI installed (libopenmpi-dev) the
# program runs sweep on the ranks of an MPI job; without it, or with
# -DTRAJROBUST_WITH_MPI=OFF, it is the same program in one process. Only the
# program links MPI: the core sees the job through include/trajrobust/cluster.h.
option(TRAJROBUST_WITH_MPI "Run commands across the ranks of an MPI job when MPI is installed" ON)
set(TRAJROBUST_HAS_MPI OFF)
if(TRAJROBUST_WITH_MPI AND NOT TRAJROBUST_FUZZ)
  # The C API from C++ (the project is CXX only), without the deprecated C++ bindings.
  set(MPI_CXX_SKIP_MPICXX ON)
  find_package(MPI COMPONENTS CXX QUIET)
  if(MPI_CXX_FOUND)
    set(TRAJROBUST_HAS_MPI ON)
    add_library(trajrobust_mpi STATIC ${CMAKE_SOURCE_DIR}/src/cluster/mpi/mpi_cluster.cpp)
    target_link_libraries(trajrobust_mpi PUBLIC trajrobust_core PRIVATE MPI::MPI_CXX)
    target_link_libraries(trajrobust_cli PRIVATE trajrobust_mpi)
    # Only main.cpp starts and ends the MPI job.
    set_source_files_properties(${CMAKE_SOURCE_DIR}/src/cli/main.cpp PROPERTIES COMPILE_DEFINITIONS TRAJROBUST_WITH_MPI=1)
    message(STATUS "trajrobust: MPI ${MPI_CXX_VERSION} found: sweep runs under mpirun and srun")
  else()
    message(STATUS "trajrobust: no MPI (libopenmpi-dev): the program runs in one process")
  endif()
endif()

# cmake --install BUILD --prefix P: P/bin/trajrobust, the shipped weights and
# architectures.json in P/share/trajrobust/models, the plot scripts in
# P/share/trajrobust/tools; the program finds them relative to itself.
include(GNUInstallDirs)
install(TARGETS trajrobust_cli RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
file(GLOB TRAJROBUST_SHIPPED_MODELS ${CMAKE_SOURCE_DIR}/models/*.safetensors)
install(FILES ${CMAKE_SOURCE_DIR}/models/architectures.json ${TRAJROBUST_SHIPPED_MODELS}
  DESTINATION ${CMAKE_INSTALL_DATADIR}/trajrobust/models)
install(PROGRAMS ${CMAKE_SOURCE_DIR}/tools/plot_density.py ${CMAKE_SOURCE_DIR}/tools/plot_study.py
  ${CMAKE_SOURCE_DIR}/tools/read_shard.py ${CMAKE_SOURCE_DIR}/tools/compare_precision.py
  DESTINATION ${CMAKE_INSTALL_DATADIR}/trajrobust/tools)

# cpack -G DEB: a Debian package whose dependencies dpkg-shlibdeps reads off the
# program's shared libraries; the figures need python3-matplotlib.
set(CPACK_PACKAGE_NAME trajrobust)
set(CPACK_PACKAGE_CONTACT "trajrobust developers")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "robustness benchmark of road-user trajectory prediction models")
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "python3")
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "python3-matplotlib, python3-numpy")
set(CPACK_DEBIAN_PACKAGE_SECTION science)
include(CPack)

if(NOT TRAJROBUST_WITH_TORCH AND (TRAJROBUST_BUILD_TESTS OR TRAJROBUST_BUILD_BENCH))
  message(STATUS "trajrobust: tests and benchmarks need libtorch; building the program only")
  set(TRAJROBUST_BUILD_TESTS OFF)
  set(TRAJROBUST_BUILD_BENCH OFF)
endif()

if(TRAJROBUST_FUZZ)
  add_executable(trajrobust_fuzz tests/fuzz/fuzz_main.cpp tests/fuzz/targets.cpp src/cli/args.cpp)
  target_link_libraries(trajrobust_fuzz PRIVATE trajrobust_core)
  target_link_options(trajrobust_fuzz PRIVATE -fsanitize=fuzzer)
endif()

if(TRAJROBUST_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  file(GLOB TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/*.cpp)
  # The fuzz targets replay tests/fuzz/regressions/ in an ordinary build (tests/test_fuzz_regressions.cpp).
  add_executable(trajrobust_tests ${TEST_SOURCES} tests/fuzz/targets.cpp src/cli/args.cpp)
  target_link_libraries(trajrobust_tests PRIVATE trajrobust_train GTest::gtest)
  # Precompiled headers: parsing GoogleTest, nlohmann::json and the standard
  # library is half of a test source's compile time (test_sweep.cpp: 13.9 s
  # without, 10.4 s with). Not for the engine: most of its sources include
  # less, and loading the 100 MB header costs them more than it saves.
  target_precompile_headers(trajrobust_tests PRIVATE <algorithm> <cstdint> <filesystem> <functional> <map> <memory>
    <string> <vector> <nlohmann/json.hpp> <gtest/gtest.h>)
  # Its flags differ in a sanitizer build that leaves training uninstrumented.
  set_source_files_properties(${CMAKE_SOURCE_DIR}/tests/test_inference.cpp ${CMAKE_SOURCE_DIR}/tests/test_training.cpp
    PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
  target_include_directories(trajrobust_tests PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(trajrobust_tests PRIVATE embree ZLIB::ZLIB ${OPENCV_IMGPROC_LIB} ${OPENCV_CORE_LIB})
  target_compile_definitions(trajrobust_tests PRIVATE
    TRAJROBUST_CLI_PATH="$<TARGET_FILE:trajrobust_cli>"
    TRAJROBUST_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
    TRAJROBUST_CORE_LIBRARY="$<TARGET_FILE:trajrobust_core>")
  # Whether the program it runs under mpirun is an MPI program (tests/test_mpi.cpp only).
  set_source_files_properties(${CMAKE_SOURCE_DIR}/tests/test_mpi.cpp PROPERTIES
    COMPILE_DEFINITIONS TRAJROBUST_CLI_HAS_MPI=$<BOOL:${TRAJROBUST_HAS_MPI}>)
  add_dependencies(trajrobust_tests trajrobust_cli)
  # Tests whose name has "Slow" go to the slow tier (ctest -L slow), the Faults
  # suite to the fault tier (ctest -L faults), the rest to default.
  gtest_discover_tests(trajrobust_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "-*Slow*:Faults.*:Mpi.*"
    PROPERTIES LABELS default)
  gtest_discover_tests(trajrobust_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "*Slow*"
    PROPERTIES LABELS slow)
  gtest_discover_tests(trajrobust_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "Faults.*"
    PROPERTIES LABELS faults)
  # The MPI tier (ctest -L mpi, make -f Makefile.ci test-mpi): mpirun on localhost.
  gtest_discover_tests(trajrobust_tests DISCOVERY_TIMEOUT 60 TEST_FILTER "Mpi.*"
    PROPERTIES LABELS mpi)
endif()

if(TRAJROBUST_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  file(GLOB BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/bench/*.cpp)
  add_executable(trajrobust_bench ${BENCH_SOURCES})
  target_include_directories(trajrobust_bench PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(trajrobust_bench PRIVATE trajrobust_train benchmark::benchmark ${DNNL_LIBRARY} OpenMP::OpenMP_CXX
    embree ${OPENCV_IMGPROC_LIB} ${OPENCV_CORE_LIB})
endif()
