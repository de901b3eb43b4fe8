#include <catch2/catch.hpp>

#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iterator>

#include "core/error.h"
#include "io/atomic_file.h"

using namespace pup::io;
namespace fs = std::filesystem;

namespace {

struct TempDir {
  fs::path p;
  TempDir() {
    static int k = 0;
    p = fs::temp_directory_path() / ("pup_af_" + std::to_string(::getpid()) + "_" + std::to_string(k++));
    fs::remove_all(p);
    fs::create_directories(p);
  }
  ~TempDir() { fs::remove_all(p); }
  std::string file(const std::string& n) const { return (p / n).string(); }
  size_t count() const { return size_t(std::distance(fs::directory_iterator(p), fs::directory_iterator())); }
};

std::string slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

}  // namespace

TEST_CASE("io.atomic_file: writes bytes, replaces old content, leaves no temporary") {
  TempDir dir;
  std::string path = dir.file("out.bin");
  write_file_atomic(path, std::string_view("first\0x", 7));
  CHECK(slurp(path) == std::string("first\0x", 7));
  ::chmod(path.c_str(), 0640);
  write_file_atomic(path, "second");
  CHECK(slurp(path) == "second");
  struct stat st;
  REQUIRE(::stat(path.c_str(), &st) == 0);
  CHECK((st.st_mode & 0777) == 0640);  // a replaced file keeps its permissions
  CHECK(dir.count() == 1);
}

TEST_CASE("io.atomic_file: callback writers, large and text") {
  TempDir dir;
  std::string path = dir.file("big.bin");
  // Mixed small and >1 MiB pieces cross the sink's buffer boundary both ways.
  std::string big(3 << 20, 'x');
  for (size_t i = 0; i < big.size(); ++i) big[i] = char(i * 131 % 251);
  write_file_atomic(path, [&](ByteSink& s) {
    s.write("head");
    s.write(big.data(), big.size());
    for (int i = 0; i < 1000; ++i) s.write(big.data() + i * 1000, 1000);
  });
  std::string want = "head" + big + big.substr(0, 1000 * 1000);
  CHECK(slurp(path) == want);

  std::string txt = dir.file("rig.txt");
  write_text_atomic(txt, [](std::ostream& os) { os << "joints " << 3 << '\n' << 0.5 << "\n"; });
  CHECK(slurp(txt) == "joints 3\n0.5\n");
}

TEST_CASE("io.atomic_file: a failing writer leaves the old file intact and no debris") {
  TempDir dir;
  std::string path = dir.file("keep.txt");
  write_file_atomic(path, "old");
  auto boom = [](ByteSink& s) {
    s.write("partial new content");
    throw pup::Error("[test] writer failed");
  };
  CHECK_THROWS_WITH(write_file_atomic(path, boom), "[test] writer failed");
  CHECK(slurp(path) == "old");
  CHECK(dir.count() == 1);

  std::string fresh = dir.file("fresh.txt");
  CHECK_THROWS(write_text_atomic(fresh, [](std::ostream& os) {
    os << "half";
    throw pup::Error("[test] text failed");
  }));
  CHECK_FALSE(fs::exists(fresh));
  CHECK(dir.count() == 1);

  CHECK_THROWS_WITH(write_file_atomic(dir.file("no/such/dir/x"), "x"),
                    Catch::Contains("cannot create a temporary file next to") && Catch::Contains("no/such/dir/x"));
}

TEST_CASE("io.atomic_file: same_file and refusing to overwrite an input") {
  TempDir dir;
  std::string in = dir.file("in.txt");
  write_file_atomic(in, "input");
  fs::create_symlink(in, dir.file("link.txt"));
  fs::create_hard_link(in, dir.file("hard.txt"));
  std::string dotted = (dir.p / "." / "in.txt").string();
  CHECK(same_file(in, in));
  CHECK(same_file(in, dotted));
  CHECK(same_file(in, dir.file("link.txt")));
  CHECK(same_file(in, dir.file("hard.txt")));
  write_file_atomic(dir.file("other.txt"), "input");
  CHECK_FALSE(same_file(in, dir.file("other.txt")));  // equal content, different file
  CHECK_FALSE(same_file(in, dir.file("missing.txt")));
  CHECK_FALSE(same_file(dir.file("missing.txt"), dir.file("missing.txt")));

  AtomicWriteOptions opts{{in}};
  for (const std::string& target : {in, dotted, dir.file("link.txt"), dir.file("hard.txt")}) {
    INFO(target);
    CHECK_THROWS_WITH(write_file_atomic(target, "clobber", opts),
                      Catch::Contains("refusing to overwrite") && Catch::Contains("same file as the input"));
  }
  CHECK(slurp(in) == "input");
  write_file_atomic(dir.file("out.txt"), "fine", opts);
  CHECK(slurp(dir.file("out.txt")) == "fine");
}
