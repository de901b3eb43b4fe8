cmake_minimum_required(VERSION 3.20)
project(puppeteer_cpp VERSION 0.1.0 LANGUAGES CXX)

# Why globs: many modules grow in parallel; each folder's sources form one library, and a test is one
# file. CONFIGURE_DEPENDS re-globs on build so a new file never needs a CMake edit.

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(PUP_NATIVE "Compile for the build machine's CPU (-march=native)" ON)
option(PUP_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(PUP_BUILD_TESTS "Build the Catch2 test suite" ON)
option(PUP_BUILD_BENCH "Build the Google Benchmark targets" ON)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

find_package(OpenMP REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)

add_compile_options(-Wall -Wextra -Wno-unused-parameter)
if(CMAKE_BUILD_TYPE STREQUAL "Release")
  add_compile_options(-O3)
endif()
if(PUP_NATIVE)
  add_compile_options(-march=native)
endif()
if(PUP_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# One library per folder; a folder without sources yet is an INTERFACE target so the dependency
# chain core <- nn <- rig <- anim <- io stays fixed while the folders fill up.
function(pup_library name dir)
  file(GLOB_RECURSE srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*.cpp)
  if(srcs)
    add_library(${name} STATIC ${srcs})
    target_include_directories(${name} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
    set(${name}_SCOPE PUBLIC PARENT_SCOPE)
  else()
    add_library(${name} INTERFACE)
    target_include_directories(${name} INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
    set(${name}_SCOPE INTERFACE PARENT_SCOPE)
  endif()
endfunction()

pup_library(pup_core core)
target_link_libraries(pup_core ${pup_core_SCOPE} OpenMP::OpenMP_CXX)
pup_library(pup_nn nn)
target_link_libraries(pup_nn ${pup_nn_SCOPE} pup_core)
pup_library(pup_rig rig)
target_link_libraries(pup_rig ${pup_rig_SCOPE} pup_nn Eigen3::Eigen)
pup_library(pup_anim anim)
target_link_libraries(pup_anim ${pup_anim_SCOPE} pup_rig)

# io/ is the only library that sees the file-format packages (privately: nothing leaks upward).
find_package(nlohmann_json 3 REQUIRED)
find_package(TinyGLTF REQUIRED)
pup_library(pup_io io)
if(pup_io_SCOPE STREQUAL "PUBLIC")
  target_link_libraries(pup_io PUBLIC pup_anim PRIVATE nlohmann_json::nlohmann_json TinyGLTF::TinyGLTF)
  target_include_directories(pup_io PRIVATE /usr/include/stb)
else()
  target_link_libraries(pup_io INTERFACE pup_anim)
endif()

# Training sits above io: it reads datasets and writes checkpoints. Inference never links it.
pup_library(pup_train train)
target_link_libraries(pup_train ${pup_train_SCOPE} pup_io)

file(GLOB _cli_srcs CONFIGURE_DEPENDS cli/*.cpp)
add_executable(puppeteer ${_cli_srcs})
target_link_libraries(puppeteer PRIVATE pup_train)

if(PUP_BUILD_TESTS)
  enable_testing()
  find_package(Catch2 2 REQUIRED)
  include(Catch)
  add_library(pup_catch_main OBJECT tests/catch_main.cpp)
  target_link_libraries(pup_catch_main PUBLIC Catch2::Catch2)
  # One executable per test file: tests/<area>/<name>.cpp -> test_<area>_<name>.
  file(GLOB_RECURSE _tests CONFIGURE_DEPENDS tests/*/*.cpp)
  foreach(t ${_tests})
    get_filename_component(_name ${t} NAME_WE)
    get_filename_component(_dir ${t} DIRECTORY)
    get_filename_component(_area ${_dir} NAME)
    set(_target test_${_area}_${_name})
    add_executable(${_target} ${t} $<TARGET_OBJECTS:pup_catch_main>)
    target_include_directories(${_target} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/tests)
    target_link_libraries(${_target} PRIVATE pup_train Catch2::Catch2)
    target_compile_definitions(${_target} PRIVATE
      PUP_SHARED_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../shared"
      PUP_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}"
      PUP_BINARY_DIR="${CMAKE_BINARY_DIR}")
    if(_area STREQUAL "cli" OR _area STREQUAL "reliability")
      add_dependencies(${_target} puppeteer)  # these tests run the real binary
    endif()
    catch_discover_tests(${_target} PROPERTIES SKIP_RETURN_CODE 4)
  endforeach()
endif()

if(PUP_BUILD_BENCH)
  find_package(benchmark QUIET)
  file(GLOB _benches CONFIGURE_DEPENDS bench/*.cpp)
  if(benchmark_FOUND AND _benches)
    foreach(b ${_benches})
      get_filename_component(_name ${b} NAME_WE)
      add_executable(bench_${_name} ${b})
      target_link_libraries(bench_${_name} PRIVATE pup_train benchmark::benchmark_main Eigen3::Eigen)
      target_compile_definitions(bench_${_name} PRIVATE PUP_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
    endforeach()
  endif()
endif()

# ==== BEGIN puppeteer_api: embedding library, install rules and CMake package (issue 11) ====
# The installed library is self-contained: it carries the object files of the internal libraries
# (static by default, shared with -DBUILD_SHARED_LIBS=ON), so a consumer links one library plus
# the runtime ones (libgomp; libtinygltf), and none of the internal targets is exported.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
file(GLOB _api_srcs CONFIGURE_DEPENDS api/*.cpp)
set(_api_objs)
foreach(_lib pup_core pup_nn pup_rig pup_anim pup_io)
  get_target_property(_type ${_lib} TYPE)
  if(_type STREQUAL "STATIC_LIBRARY")
    list(APPEND _api_objs $<TARGET_OBJECTS:${_lib}>)
    if(BUILD_SHARED_LIBS)
      set_target_properties(${_lib} PROPERTIES POSITION_INDEPENDENT_CODE ON)
    endif()
  endif()
endforeach()
add_library(puppeteer_api ${_api_srcs} ${_api_objs})
add_library(Puppeteer::puppeteer ALIAS puppeteer_api)
set_target_properties(puppeteer_api PROPERTIES OUTPUT_NAME puppeteer EXPORT_NAME puppeteer
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})
target_include_directories(puppeteer_api PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/puppeteer>)
target_link_libraries(puppeteer_api PRIVATE $<BUILD_INTERFACE:Eigen3::Eigen> OpenMP::OpenMP_CXX TinyGLTF::TinyGLTF)
if(BUILD_SHARED_LIBS)
  target_link_options(puppeteer_api PRIVATE "LINKER:--version-script=${CMAKE_CURRENT_SOURCE_DIR}/api/exports.map")
  set_property(TARGET puppeteer_api APPEND PROPERTY LINK_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/api/exports.map)
endif()

install(TARGETS puppeteer_api EXPORT PuppeteerTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES include/puppeteer/puppeteer.h include/puppeteer/puppeteer_c.h
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/puppeteer)
# The value types of puppeteer.h (std-only headers), found through include/puppeteer.
install(FILES rig/mesh.h rig/skeleton.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/puppeteer/rig)
install(EXPORT PuppeteerTargets NAMESPACE Puppeteer:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/Puppeteer)
if(BUILD_SHARED_LIBS)
  set(PUP_API_SHARED ON)
else()
  set(PUP_API_SHARED OFF)
endif()
configure_package_config_file(api/PuppeteerConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/PuppeteerConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/Puppeteer)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/PuppeteerConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/PuppeteerConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/PuppeteerConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/Puppeteer)
if(BUILD_SHARED_LIBS)
  set(PUP_PC_LIBS "")
  set(PUP_PC_LIBS_PRIVATE "-ltinygltf -fopenmp")
else()
  set(PUP_PC_LIBS "-ltinygltf -fopenmp")
  set(PUP_PC_LIBS_PRIVATE "")
endif()
# Relative to the .pc file, so the package stays usable after `cmake --install --prefix` elsewhere.
file(RELATIVE_PATH PUP_PC_PREFIX /_/${CMAKE_INSTALL_LIBDIR}/pkgconfig /_)
configure_file(api/puppeteer.pc.in ${CMAKE_CURRENT_BINARY_DIR}/puppeteer.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/puppeteer.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

if(PUP_BUILD_TESTS)
  enable_language(C)
  add_executable(test_api_c tests/api/c_api_test.c)
  target_link_libraries(test_api_c PRIVATE puppeteer_api)
  add_test(NAME cli.api_c COMMAND test_api_c ${CMAKE_CURRENT_SOURCE_DIR}/samples/0AD_crow/0AD_crow.glb
    ${CMAKE_CURRENT_BINARY_DIR}/api_c_test
    ${CMAKE_CURRENT_SOURCE_DIR}/../shared/fixtures/skeleton_tiny/weights.safetensors
    ${CMAKE_CURRENT_SOURCE_DIR}/../shared/fixtures/skinning_tiny/weights.safetensors)
  if(TARGET test_api_api)
    target_link_libraries(test_api_api PRIVATE puppeteer_api)
  endif()
  add_test(NAME cli.api_install COMMAND ${CMAKE_COMMAND} -DBIN=${CMAKE_CURRENT_BINARY_DIR}
    -DSRC=${CMAKE_CURRENT_SOURCE_DIR} -DWORK=${CMAKE_CURRENT_BINARY_DIR}/api_install_test
    -DCXX=${CMAKE_CXX_COMPILER} "-DLINK_FLAGS=$<$<BOOL:${PUP_SANITIZE}>:-fsanitize=address,undefined>"
    -P ${CMAKE_CURRENT_SOURCE_DIR}/api/install_test.cmake)
  add_test(NAME cli.readme_snippets COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_CURRENT_SOURCE_DIR}
    -DWORK=${CMAKE_CURRENT_BINARY_DIR}/readme_snippets -DCXX=${CMAKE_CXX_COMPILER}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/api/readme_snippets.cmake)
endif()
# ==== END puppeteer_api ====
