# A project that uses nanotune as an installed package: find_package and the
# namespaced targets, nothing from nanotune's source tree.
cmake_minimum_required(VERSION 3.25)
project(nanotune_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(nanotune 0.2 REQUIRED)
add_executable(consumer main.cc)
target_link_libraries(consumer PRIVATE nanotune::nn)
# Every module links from the package too (a private dependency of a static library,
# such as quant's zlib, must be found by the package's own config).
add_executable(consumer_all_modules all_modules.cc)
target_link_libraries(consumer_all_modules PRIVATE nanotune::services nanotune::quant nanotune::gapmodel
  nanotune::experiments nanotune::report nanotune::sim)
