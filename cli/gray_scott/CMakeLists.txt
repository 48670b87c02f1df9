# gray_scott: the in-situ example (README.md here). Built with the project (then it links the
# in-tree library), or on its own against an installed Tessera, as any application would:
#   cmake -S cli/gray_scott -B build-gs -DCMAKE_PREFIX_PATH=/path/to/prefix && cmake --build build-gs
# (tests/package/ does the latter in CI).
cmake_minimum_required(VERSION 3.20)
if(NOT TARGET tessera_lib)
  project(gray_scott LANGUAGES CXX)
  set(CMAKE_CXX_STANDARD 17)
  set(CMAKE_CXX_STANDARD_REQUIRED ON)
  if(NOT CMAKE_BUILD_TYPE)
    set(CMAKE_BUILD_TYPE Release)
  endif()
  find_package(Tessera 0.1 REQUIRED)
  set(_tessera Tessera::tessera)
else()
  set(_tessera tessera_lib)
endif()
find_package(MPI REQUIRED COMPONENTS CXX)
find_package(OpenImageIO REQUIRED CONFIG)
add_executable(gray_scott gray_scott.cpp)
target_link_libraries(gray_scott PRIVATE ${_tessera} MPI::MPI_CXX OpenImageIO::OpenImageIO)
