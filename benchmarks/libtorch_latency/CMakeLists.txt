# Batch-1 latency of an exported fuzzyrl controller under libtorch (torch::jit::load).
#   cmake -S benchmarks/libtorch_latency -B build/libtorch_latency \
#         -DCMAKE_PREFIX_PATH="$(python -c 'import torch; print(torch.utils.cmake_prefix_path)')"
#   cmake --build build/libtorch_latency -j2
#   build/libtorch_latency/latency policy.pt [inputs] [calls]
cmake_minimum_required(VERSION 3.18)
project(libtorch_latency CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
find_package(Torch REQUIRED)
add_executable(latency main.cpp)
target_link_libraries(latency "${TORCH_LIBRARIES}")
