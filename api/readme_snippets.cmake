# cli.readme_snippets: the C++ blocks of README.md, joined in order into one main(), must compile
# against the public headers, so the library examples users copy stay true.
# -DSRC=<source dir> -DWORK=<scratch dir> -DCXX=<compiler>
file(READ "${SRC}/README.md" readme)
# C++ is full of semicolons, CMake's list separator: carry them as a placeholder until the end.
string(REPLACE ";" "@PUP_SEMI@" readme "${readme}")
string(REGEX MATCHALL "```cpp\n[^`]*```" blocks "${readme}")
list(LENGTH blocks n)
if(n EQUAL 0)
  message(FATAL_ERROR "[readme_snippets] README.md: got no ```cpp block, expected the library examples")
endif()
file(MAKE_DIRECTORY "${WORK}")
# Later blocks reuse the names of the first (mesh, rig): each block is its own scope, so the
# earlier ones are repeated as a prefix of every later block.
set(src "#include \"puppeteer/puppeteer.h\"\n#include \"puppeteer/puppeteer_c.h\"\nint main() {\n")
set(prefix "")
foreach(b IN LISTS blocks)
  string(REGEX REPLACE "^```cpp\n" "" b "${b}")
  string(REGEX REPLACE "```$" "" b "${b}")
  string(APPEND src "{\n${prefix}${b}}\n")
  string(APPEND prefix "${b}")
endforeach()
string(APPEND src "return 0@PUP_SEMI@\n}\n")
string(REPLACE "@PUP_SEMI@" ";" src "${src}")
file(WRITE "${WORK}/readme_snippets.cpp" "${src}")
execute_process(COMMAND "${CXX}" -std=c++20 -fsyntax-only -Wall -Werror -Wno-unused-variable
                        -Wno-unused-but-set-variable -Wno-unused-parameter
                        -I "${SRC}/include" -I "${SRC}" "${WORK}/readme_snippets.cpp"
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "[readme_snippets] ${n} README C++ block(s) do not compile (${WORK}/readme_snippets.cpp):\n${out}${err}")
endif()
message(STATUS "[readme_snippets] ${n} README C++ block(s) compile")
