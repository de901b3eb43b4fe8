#include <catch2/catch.hpp>

#include "rig/skeleton.h"

using namespace pup::rig;

TEST_CASE("skeleton.types: sort_parents_first reorders any tree and rejects cycles and two roots") {
  Skeleton s;
  s.names = {"hand", "root", "arm", "head"};
  s.joints = {{3, 0, 0}, {0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  s.parents = {2, -1, 1, 1};
  std::vector<int32_t> order;
  Skeleton r = sort_parents_first(s, &order);
  validate(r, "test");
  CHECK(r.names == std::vector<std::string>{"root", "arm", "head", "hand"});
  CHECK(r.parents == std::vector<int32_t>{-1, 0, 0, 1});
  CHECK(order == std::vector<int32_t>{1, 2, 3, 0});
  CHECK(r.joints[3][0] == 3);
  s.parents = {2, 0, 1, 1};  // 0 -> 2 -> 1 -> 0
  CHECK_THROWS_WITH(sort_parents_first(s), Catch::Contains("no root"));
  s.parents = {-1, -1, 1, 1};
  CHECK_THROWS_WITH(sort_parents_first(s), Catch::Contains("two roots"));
  CHECK_THROWS_WITH(validate(s, "rig.txt"), Catch::Contains("[rig.txt]"));
}

TEST_CASE("skin.types: keep_top_k keeps the strongest influences and renormalises") {
  SkinWeights w;
  w.num_vertices = 2;
  w.num_joints = 5;
  w.w = {0.1f, 0.4f, 0.2f, 0.2f, 0.1f, 0, 0, 0, 0, 0};
  SkinWeights t = keep_top_k(w, 2);
  CHECK(t.at(0, 1) == Approx(0.4 / 0.6));
  CHECK(t.at(0, 2) == Approx(0.2 / 0.6));  // tie with joint 3: the lower index wins
  CHECK(t.at(0, 3) == 0);
  CHECK(t.at(1, 0) == 0);  // an unweighted vertex stays unweighted
}
