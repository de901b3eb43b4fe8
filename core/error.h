#pragma once
// Errors inside the library are exceptions carrying a message of the form
// "[where] what: got X, expected Y". The embedding API (issue 11) turns them into Status values at
// its boundary; nothing else catches them.
#include <sstream>
#include <stdexcept>
#include <string>

namespace pup {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& msg) : std::runtime_error(msg) {}
};

namespace detail {
inline void fmt_into(std::ostringstream&) {}
template <class T, class... R>
void fmt_into(std::ostringstream& os, const T& v, const R&... rest) {
  os << v;
  fmt_into(os, rest...);
}
}  // namespace detail

// str(a, b, c) concatenates anything with operator<<.
template <class... A>
std::string str(const A&... a) {
  std::ostringstream os;
  detail::fmt_into(os, a...);
  return os.str();
}

[[noreturn]] inline void fail(const std::string& where, const std::string& what) {
  throw Error("[" + where + "] " + what);
}

}  // namespace pup

// PUP_CHECK(cond, where, parts...) throws pup::Error("[where] parts...") when cond is false.
#define PUP_CHECK(cond, where, ...)                         \
  do {                                                      \
    if (!(cond)) ::pup::fail((where), ::pup::str(__VA_ARGS__)); \
  } while (0)
