# ctest cli.api_install: install the package into a fresh prefix, build tests/api/consumer against
# it with find_package(Puppeteer), rig the sample and check the GLB. Arguments (-D): BIN (build
# tree), SRC (source tree), WORK (scratch folder), CXX (compiler).
foreach(v BIN SRC WORK CXX)
  if(NOT DEFINED ${v})
    message(FATAL_ERROR "install_test: -D${v}= is required")
  endif()
endforeach()
file(REMOVE_RECURSE "${WORK}")

function(step what)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "install_test: ${what} failed (${rc})\n${out}\n${err}")
  endif()
  set(step_output "${out}" PARENT_SCOPE)
endfunction()

step("install" "${CMAKE_COMMAND}" --install "${BIN}" --prefix "${WORK}/prefix")
step("configure consumer" "${CMAKE_COMMAND}" -S "${SRC}/tests/api/consumer" -B "${WORK}/build"
     -DCMAKE_BUILD_TYPE=Release "-DCMAKE_PREFIX_PATH=${WORK}/prefix" "-DCMAKE_CXX_COMPILER=${CXX}"
     "-DCMAKE_EXE_LINKER_FLAGS=${LINK_FLAGS}")
step("build consumer" "${CMAKE_COMMAND}" --build "${WORK}/build")
step("run consumer" "${WORK}/build/consumer" "${SRC}/samples/0AD_crow/0AD_crow.glb" "${WORK}/crow_rigged.glb")
message(STATUS "${step_output}")

if(NOT EXISTS "${WORK}/crow_rigged.glb")
  message(FATAL_ERROR "install_test: the consumer wrote no ${WORK}/crow_rigged.glb")
endif()
file(SIZE "${WORK}/crow_rigged.glb" size)
file(READ "${WORK}/crow_rigged.glb" magic LIMIT 4 HEX)
if(size LESS 1000 OR NOT magic STREQUAL "676c5446")
  message(FATAL_ERROR "install_test: ${WORK}/crow_rigged.glb is not a GLB (size ${size}, magic '${magic}')")
endif()

# The same consumer through pkg-config, when the machine has it.
find_program(PKG_CONFIG_EXE pkg-config)
if(PKG_CONFIG_EXE)
  set(ENV{PKG_CONFIG_PATH} "${WORK}/prefix/lib/pkgconfig")
  step("pkg-config" "${PKG_CONFIG_EXE}" --cflags --libs puppeteer)
  string(STRIP "${step_output}" flags)
  separate_arguments(flags UNIX_COMMAND "${flags}")
  # LINK_FLAGS: the sanitizer runtime when the library was built with PUP_SANITIZE.
  separate_arguments(extra UNIX_COMMAND "${LINK_FLAGS}")
  step("pkg-config build" "${CXX}" -std=c++20 "${SRC}/tests/api/consumer/main.cc" -o "${WORK}/consumer_pc" ${flags}
       ${extra} "-Wl,-rpath,${WORK}/prefix/lib")
  step("run pkg-config consumer" "${WORK}/consumer_pc" "${SRC}/samples/0AD_crow/0AD_crow.glb" "${WORK}/crow_pc.glb")
  file(SIZE "${WORK}/crow_pc.glb" size_pc)
  if(NOT size_pc EQUAL size)
    message(FATAL_ERROR "install_test: the pkg-config consumer wrote ${size_pc} bytes, the CMake one ${size}")
  endif()
endif()
