# An out-of-tree project using the installed package, as an embedding user would.
cmake_minimum_required(VERSION 3.20)
project(puppeteer_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
find_package(Puppeteer 0.1 REQUIRED)
# main.cc, not main.cpp: the parent project builds every tests/**/*.cpp as a Catch2 test.
add_executable(consumer main.cc)
target_link_libraries(consumer PRIVATE Puppeteer::puppeteer)
