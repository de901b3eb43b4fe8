#include <catch2/catch.hpp>

#include "cli_util.h"

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

namespace fs = std::filesystem;

namespace {

using pup::test::puppeteer;
using pup::test::Run;

fs::path scratch(const std::string& name) { return pup::test::scratch("cli_batch", name); }
const std::string kCrow = std::string(PUP_SOURCE_DIR) + "/samples/0AD_crow/0AD_crow.glb";
bool has(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

std::vector<std::string> json_lines(const std::string& out) {
  std::vector<std::string> lines;
  std::istringstream in(out);
  std::string l;
  while (std::getline(in, l))
    if (!l.empty() && l[0] == '{') lines.push_back(l);
  return lines;
}

}  // namespace

TEST_CASE("cli.batch: a folder with a good and a broken mesh goes on past the failure") {
  fs::path in = scratch("in"), out = scratch("out");
  fs::create_directories(in / "a");
  fs::create_directories(in / "b");
  fs::copy_file(kCrow, in / "a" / "crow.glb", fs::copy_options::overwrite_existing);
  fs::copy_file(kCrow, in / "b" / "crow.glb", fs::copy_options::overwrite_existing);
  std::ofstream(in / "a" / "broken.obj") << "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n";
  Run r = puppeteer("batch '" + in.string() + "' -o '" + out.string() + "' --rig-txt --joints 12");
  INFO(r.out);
  CHECK(r.code == 2);
  auto lines = json_lines(r.out);
  REQUIRE(lines.size() == 3);  // name order: a/broken.obj, a/crow.glb, b/crow.glb
  CHECK(has(lines[0], "\"status\":\"error\",\"exit_code\":2"));
  CHECK(has(lines[0], "broken.obj"));
  CHECK(has(lines[0], "non-finite"));
  CHECK(has(lines[1], "\"status\":\"ok\",\"exit_code\":0"));
  CHECK(has(lines[1], "\"report\":{\"input\""));
  CHECK(has(lines[2], "crow_2.glb"));  // the repeated name gets a suffix
  CHECK(fs::exists(out / "crow.glb"));
  CHECK(fs::exists(out / "crow_2.glb"));
  CHECK(fs::exists(out / "crow.txt"));
  CHECK(has(r.out, "batch: 2 ok, 1 failed"));
}

TEST_CASE("cli.batch: a list file, all good, exits 0 with previews") {
  fs::path dir = scratch("list"), out = scratch("list_out");
  fs::create_directories(dir);
  fs::copy_file(kCrow, dir / "bird.glb", fs::copy_options::overwrite_existing);
  std::ofstream(dir / "list.txt") << "# assets\n\nbird.glb\n";
  Run r = puppeteer("batch '" + (dir / "list.txt").string() + "' -o '" + out.string() + "' --previews --quiet");
  INFO(r.out);
  CHECK(r.code == 0);
  auto lines = json_lines(r.out);
  REQUIRE(lines.size() == 1);
  CHECK(has(lines[0], "\"status\":\"ok\""));
  CHECK(has(lines[0], "\"joints\":"));
  CHECK(fs::exists(out / "bird.glb"));
  CHECK(fs::exists(out / "bird_preview" / "front.png"));
  CHECK(!has(r.out, "batch: "));  // --quiet
}

TEST_CASE("cli.batch: usage errors and an empty input") {
  CHECK(puppeteer("batch").code == 1);
  CHECK(puppeteer("batch somewhere").code == 1);  // no -o
  CHECK(puppeteer("batch x -o y --frobnicate").code == 1);
  CHECK(puppeteer("batch x -o y --preview d").code == 1);
  fs::path empty = scratch("empty");
  fs::create_directories(empty);
  Run r = puppeteer("batch '" + empty.string() + "' -o '" + scratch("empty_out").string() + "'");
  CHECK(r.code == 2);
  CHECK(has(r.out, "no mesh files"));
  CHECK(puppeteer("batch /nonexistent/list.txt -o '" + scratch("o").string() + "'").code == 2);
}
