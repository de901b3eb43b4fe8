#include <catch2/catch.hpp>

#include <omp.h>

#include <cmath>
#include <limits>

#include "core/ops/index.h"
#include "core/pup.h"
#include "gradcheck.h"

using namespace pup;
using pup::test::rand64;
using V = std::vector<Tensor>;
using I = std::vector<int64_t>;
using D = std::vector<double>;
using Catch::Contains;

namespace {

Tensor i64(const I& v, const Shape& s) { return from_vector<int64_t>(v, s, DType::I64); }
Tensor f64(const D& v, const Shape& s) { return from_vector<double>(v, s, DType::F64); }
D dv(const Tensor& t) { return t.to_vector<double>(); }
I iv(const Tensor& t) { return t.to_vector<int64_t>(); }

// Naive twins: element-by-element definitions on contiguous 3-D copies, nothing shared with the
// kernels.
struct Dense3 {
  Shape s;
  D v;
  explicit Dense3(const Tensor& t) : s(t.shape()), v(dv(t)) {}
  double at(int64_t a, int64_t b, int64_t c) const { return v[size_t((a * s[1] + b) * s[2] + c)]; }
};

D naive_gather3(const Tensor& x, int64_t dim, const Tensor& index) {
  Dense3 X(x), Ix(index);
  D out;
  for (int64_t a = 0; a < Ix.s[0]; ++a)
    for (int64_t b = 0; b < Ix.s[1]; ++b)
      for (int64_t c = 0; c < Ix.s[2]; ++c) {
        int64_t k = int64_t(Ix.at(a, b, c));
        out.push_back(dim == 0 ? X.at(k, b, c) : dim == 1 ? X.at(a, k, c) : X.at(a, b, k));
      }
  return out;
}

D naive_scatter_add3(const Tensor& base, int64_t dim, const Tensor& index, const Tensor& src) {
  Dense3 B(base), Ix(index), S(src);
  D out = B.v;
  for (int64_t a = 0; a < Ix.s[0]; ++a)
    for (int64_t b = 0; b < Ix.s[1]; ++b)
      for (int64_t c = 0; c < Ix.s[2]; ++c) {
        int64_t k = int64_t(Ix.at(a, b, c));
        int64_t pa = dim == 0 ? k : a, pb = dim == 1 ? k : b, pc = dim == 2 ? k : c;
        out[size_t((pa * B.s[1] + pb) * B.s[2] + pc)] += S.at(a, b, c);
      }
  return out;
}

// Insertion sort: stable by construction.
std::pair<D, I> naive_sort_row(const D& row, bool descending) {
  I idx;
  for (int64_t i = 0; i < int64_t(row.size()); ++i) {
    size_t p = idx.size();
    while (p > 0) {
      double prev = row[size_t(idx[p - 1])], cur = row[size_t(i)];
      bool move = descending ? cur > prev : cur < prev;
      if (!move) break;
      --p;
    }
    idx.insert(idx.begin() + int64_t(p), i);
  }
  D vals;
  for (int64_t k : idx) vals.push_back(row[size_t(k)]);
  return {vals, idx};
}

}  // namespace

// ---------------------------------------------------------------------------------------------

TEST_CASE("core.index: concat and stack values for floats and integers") {
  Tensor a = i64({1, 2, 3, 4}, {2, 2}), b = i64({5, 6}, {1, 2});
  Tensor c0 = concat({a, b}, 0);
  CHECK(c0.shape() == Shape{3, 2});
  CHECK(c0.dtype() == DType::I64);
  CHECK(iv(c0) == I{1, 2, 3, 4, 5, 6});
  Tensor c1 = concat({a, transpose(i64({7, 8}, {1, 2}), 0, 1)}, -1);
  CHECK(iv(c1) == I{1, 2, 7, 3, 4, 8});
  // PyTorch skips 1-D empty tensors whatever the other shapes are.
  Tensor e = zeros({0}, DType::I64);
  CHECK(iv(concat({e, a, e}, 1)) == I{1, 2, 3, 4});
  CHECK(concat({e, e}).shape() == Shape{0});
  Tensor s = stack({f64({1, 2}, {2}), f64({3, 4}, {2})}, 1);
  CHECK(s.shape() == Shape{2, 2});
  CHECK(dv(s) == D{1, 3, 2, 4});
  CHECK(dv(stack({f64({1, 2}, {2}), f64({3, 4}, {2})}, 0)) == D{1, 2, 3, 4});
  Tensor bools = concat({gt(f64({1, -1}, {2}), 0.0), gt(f64({2}, {1}), 0.0)});
  CHECK(bools.dtype() == DType::Bool);
  CHECK(iv(bools) == I{1, 0, 1});

  CHECK_THROWS_WITH(concat({a, f64({1, 2}, {1, 2})}), Contains("[concat] dtype of input 1"));
  CHECK_THROWS_WITH(concat({a, i64({1, 2, 3}, {1, 3})}, 0), Contains("[concat] shape of input 1"));
  CHECK_THROWS_WITH(concat({}), Contains("[concat]"));
  CHECK_THROWS_WITH(stack({a, b}), Contains("[stack] shape of input 1"));
}

TEST_CASE("core.index: split, chunk and unbind give views") {
  Tensor x = reshape(arange(10, DType::F64), {5, 2});
  auto p = split(x, 2);
  REQUIRE(p.size() == 3);
  CHECK(p[2].shape() == Shape{1, 2});
  CHECK(dv(p[1]) == D{4, 5, 6, 7});
  CHECK(p[1].storage() == x.storage());
  auto q = split(x, I{1, 4}, 0);
  REQUIRE(q.size() == 2);
  CHECK(dv(q[0]) == D{0, 1});
  CHECK(q[1].shape() == Shape{4, 2});
  auto c = chunk(arange(5, DType::F64), 4);  // ceil(5/4) = 2: three pieces, as torch.chunk
  REQUIRE(c.size() == 3);
  CHECK(dv(c[2]) == D{4});
  CHECK(chunk(zeros({0, 3}), 3).size() == 3);
  CHECK(split(zeros({0, 3}), 2).size() == 1);
  auto u = unbind(x, 1);
  REQUIRE(u.size() == 2);
  CHECK(dv(u[1]) == D{1, 3, 5, 7, 9});
  CHECK_THROWS_WITH(split(x, I{1, 2}, 0), Contains("[split] sum of split sizes: got 3, expected 5"));
  CHECK_THROWS_WITH(split(x, 0), Contains("[split] split_size: got 0"));
  CHECK_THROWS_WITH(chunk(x, 0), Contains("[chunk] chunks: got 0"));
}

TEST_CASE("core.index: pad modes against hand-computed values") {
  Tensor x = f64({1, 2, 3}, {3});
  CHECK(dv(pad(x, {2, 1}, 9.0)) == D{9, 9, 1, 2, 3, 9});
  CHECK(dv(pad(x, {-1, 2})) == D{2, 3, 0, 0});
  CHECK(dv(pad(x, {-3, 1}, 5.0)) == D{5});
  CHECK(dv(pad(x, {2, 1}, PadMode::Reflect)) == D{3, 2, 1, 2, 3, 2});
  CHECK(dv(pad(x, {2, 1}, PadMode::Replicate)) == D{1, 1, 1, 2, 3, 3});
  CHECK(dv(pad(x, {2, 1}, PadMode::Circular)) == D{2, 3, 1, 2, 3, 1});
  CHECK(dv(pad(x, {-1, 1}, PadMode::Replicate)) == D{2, 3, 3});
  // Pairs start from the last axis: {left, right, top, bottom}.
  Tensor m = f64({1, 2, 3, 4}, {2, 2});
  Tensor pm = pad(m, {1, 0, 0, 1});
  CHECK(pm.shape() == Shape{3, 3});
  CHECK(dv(pm) == D{0, 1, 2, 0, 3, 4, 0, 0, 0});
  CHECK(dv(pad(m, {1, 1, 1, 0}, PadMode::Replicate)) == D{1, 1, 2, 2, 1, 1, 2, 2, 3, 3, 4, 4});
  Tensor pi = pad(i64({4, 5}, {2}), {1, 1}, -1.0);
  CHECK(pi.dtype() == DType::I64);
  CHECK(iv(pi) == I{-1, 4, 5, -1});
  CHECK_THROWS_WITH(pad(x, {3, 0}, PadMode::Reflect), Contains("[pad] reflect pads of axis 0: got 3 and 0"));
  CHECK_THROWS_WITH(pad(x, {1}), Contains("[pad] pads length: got 1"));
  CHECK_THROWS_WITH(pad(x, {-2, -2}), Contains("[pad] padded size of axis 0: got -1"));
}

TEST_CASE("core.index: gather, index_select, scatter_add and index_add values") {
  Tensor x = f64({1, 2, 3, 4, 5, 6}, {2, 3});
  CHECK(dv(gather(x, 1, i64({2, 0, 1, 1}, {2, 2}))) == D{3, 1, 5, 5});
  CHECK(dv(gather(x, 0, i64({1, 0, 1}, {1, 3}))) == D{4, 2, 6});
  CHECK(iv(gather(i64({7, 8, 9}, {3}), 0, i64({2, 2, 0}, {3}))) == I{9, 9, 7});
  CHECK(dv(index_select(x, 1, i64({2, 2, 0}, {3}))) == D{3, 3, 1, 6, 6, 4});
  CHECK(dv(index_select(x, 0, from_vector<int32_t>({1}, {1}, DType::I32))) == D{4, 5, 6});
  CHECK(dv(index_select(transpose(x, 0, 1), 0, i64({1}, {1}))) == D{2, 5});

  Tensor base = f64({0, 0, 0, 0, 0, 0}, {2, 3});
  Tensor src = f64({1, 2, 3, 4}, {2, 2});
  // Row 0 sends 1 and 2 to column 2 and 0; row 1 sends 3 and 4 both to column 1.
  CHECK(dv(scatter_add(base, 1, i64({2, 0, 1, 1}, {2, 2}), src)) == D{2, 0, 1, 0, 7, 0});
  CHECK(dv(base) == D{0, 0, 0, 0, 0, 0});  // out of place
  CHECK(dv(index_add(x, 0, i64({1, 1}, {2}), f64({1, 1, 1, 2, 2, 2}, {2, 3}))) == D{1, 2, 3, 7, 8, 9});
  CHECK(iv(scatter_add(zeros({3}, DType::I64), 0, i64({0, 2, 0}, {3}), i64({5, 6, 7}, {3}))) == I{12, 0, 6});

  CHECK_THROWS_WITH(gather(x, 1, i64({3}, {1, 1})),
                    Contains("[gather] index: got 3, expected in [0, 3) for axis 1 of size 3"));
  CHECK_THROWS_WITH(gather(x, 1, i64({-1}, {1, 1})), Contains("[gather] index: got -1"));
  CHECK_THROWS_WITH(index_select(x, 0, i64({0, 2}, {2})),
                    Contains("[index_select] index: got 2, expected in [0, 2) for axis 0 of size 2"));
  CHECK_THROWS_WITH(scatter_add(base, 0, i64({5}, {1, 1}), src),
                    Contains("[scatter_add] index: got 5, expected in [0, 2) for axis 0 of size 2"));
  CHECK_THROWS_WITH(index_add(x, 1, i64({4}, {1}), f64({1, 1}, {2, 1})),
                    Contains("[index_add] index: got 4, expected in [0, 3) for axis 1 of size 3"));
  CHECK_THROWS_WITH(gather(x, 1, from_vector<int32_t>({0}, {1, 1}, DType::I32)),
                    Contains("[gather] index dtype: got i32, expected i64"));
  CHECK_THROWS_WITH(gather(x, 0, i64({0, 0, 0, 0}, {1, 4})), Contains("[gather] index shape"));
  CHECK_THROWS_WITH(scatter_add(base, 1, i64({0}, {1, 1}), f64({1}, {1})), Contains("[scatter_add] ranks"));
}

TEST_CASE("core.index: gather and scatter_add match their naive twins on strided inputs") {
  Generator g(3);
  Tensor x = uniform({4, 5, 6}, -1, 1, g, DType::F64);
  Tensor xt = permute(x, {2, 0, 1});  // [6, 4, 5], non-contiguous
  for (int64_t dim = 0; dim < 3; ++dim) {
    Shape is{3, 4, 2};
    is[dim] = 7;
    Tensor idx = uniform(is, 0, double(xt.shape()[dim]) - 1e-9, g, DType::F64).to(DType::I64);
    Tensor idx_t = transpose(idx.contiguous(), 0, 2).contiguous();  // a strided index view next
    Tensor idx_view = transpose(idx_t, 0, 2);
    CHECK(dv(gather(xt, dim, idx_view)) == naive_gather3(xt.contiguous(), dim, idx));
    Tensor src = uniform(is, -1, 1, g, DType::F64);
    Tensor base = uniform(xt.shape(), -1, 1, g, DType::F64);
    Tensor base_view = transpose(transpose(base, 0, 1).contiguous(), 0, 1);
    REQUIRE_FALSE(base_view.is_contiguous());
    D got = dv(scatter_add(base_view, dim, idx_view, src));
    D want = naive_scatter_add3(base, dim, idx, src);
    REQUIRE(got.size() == want.size());
    for (size_t i = 0; i < got.size(); ++i) CHECK(got[i] == Approx(want[i]).margin(1e-12));
  }
}

TEST_CASE("core.index: scatter_mean with empty groups and inferred size") {
  Tensor src = f64({1, 10, 2, 20, 3, 30, 4, 40}, {4, 2});
  Tensor idx = i64({0, 2, 0, 2}, {4});
  Tensor m = scatter_mean(src, idx, 4);
  CHECK(m.shape() == Shape{4, 2});
  CHECK(dv(m) == D{2, 20, 0, 0, 3, 30, 0, 0});  // slots 1 and 3 are empty: 0, not NaN
  CHECK(scatter_mean(src, idx).shape() == Shape{3, 2});
  Tensor f = scatter_mean(src.to(DType::F32), i64({1, 1, 1, 1}, {4}), 2);
  CHECK(f.dtype() == DType::F32);
  CHECK(dv(f) == D{0, 0, 2.5, 25});
  CHECK(dv(scatter_mean(f64({1, 2, 3}, {3}), i64({1, 1, 0}, {3}))) == D{3, 1.5});
  CHECK_THROWS_WITH(scatter_mean(src, idx, 2),
                    Contains("[scatter_mean] index: got 2, expected in [0, 2) for axis 0 of size 2"));
  CHECK_THROWS_WITH(scatter_mean(src, i64({0, 1}, {2}), 2), Contains("[scatter_mean] index shape"));
}

TEST_CASE("core.index: large kernels match naive loops and ignore the thread count") {
  Generator g(9);
  const int64_t N = 2000, C = 600, S = 50;  // C spans several column blocks
  Tensor src = uniform({N, C}, -1, 1, g, DType::F64);
  Tensor idx = uniform({N}, 0, S - 1e-9, g, DType::F64).to(DType::I64);
  D sv = dv(src);
  I ix = iv(idx);
  D want(size_t(S * C), 0);
  std::vector<int64_t> cnt(size_t(S), 0);
  for (int64_t n = 0; n < N; ++n) {
    ++cnt[size_t(ix[n])];
    for (int64_t c = 0; c < C; ++c) want[size_t(ix[n] * C + c)] += sv[size_t(n * C + c)];
  }
  for (int64_t s = 0; s < S; ++s)
    for (int64_t c = 0; c < C; ++c) want[size_t(s * C + c)] /= double(std::max<int64_t>(cnt[size_t(s)], 1));
  int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  D one = dv(scatter_mean(src, idx, S));
  D cs1 = dv(cumsum(src, 0));
  D cr1 = dv(cumsum(src, 1));
  D ia1 = dv(index_add(zeros({S, C}, DType::F64), 0, idx, src));
  omp_set_num_threads(std::max(threads, 2));
  D many = dv(scatter_mean(src, idx, S));
  D csn = dv(cumsum(src, 0));
  D crn = dv(cumsum(src, 1));
  D ian = dv(index_add(zeros({S, C}, DType::F64), 0, idx, src));
  omp_set_num_threads(threads);
  CHECK(one == want);  // same summation order as the naive loop: bit-identical
  CHECK(many == one);
  CHECK(csn == cs1);
  CHECK(crn == cr1);
  CHECK(ian == ia1);
  D run(size_t(C), 0);
  bool cs_ok = true;
  for (int64_t n = 0; n < N; ++n)
    for (int64_t c = 0; c < C; ++c) {
      run[size_t(c)] += sv[size_t(n * C + c)];
      cs_ok = cs_ok && cs1[size_t(n * C + c)] == run[size_t(c)];
    }
  CHECK(cs_ok);
}

TEST_CASE("core.index: sort is stable with ties and NaN sorts last") {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  Tensor x = f64({3, 1, nan, 1, 2, 3}, {6});
  auto [v, i] = sort(x);
  CHECK(iv(i) == I{1, 3, 4, 0, 5, 2});
  D vv = dv(v);
  CHECK(D(vv.begin(), vv.begin() + 5) == D{1, 1, 2, 3, 3});
  CHECK(std::isnan(vv[5]));
  auto [vd, id] = sort(x, 0, true);
  CHECK(iv(id) == I{2, 0, 5, 4, 1, 3});  // NaN first, ties keep input order
  CHECK(iv(argsort(i64({2, 2, 1, 2}, {4}))) == I{2, 0, 1, 3});
  CHECK(iv(argsort(i64({2, 2, 1, 2}, {4}), 0, true)) == I{0, 1, 3, 2});

  // Along axis 0 of a transposed view, compared with an insertion sort of each column.
  Generator g(5);
  Tensor r = uniform({7, 9}, 0, 4, g, DType::F64).to(DType::I64).to(DType::F64);
  Tensor rt = transpose(r, 0, 1);  // [9, 7]: sort each column of length 9
  for (bool desc : {false, true}) {
    auto [sv, si] = sort(rt, 0, desc);
    CHECK(si.shape() == Shape{9, 7});
    for (int64_t col = 0; col < 7; ++col) {
      D column;
      for (int64_t k = 0; k < 9; ++k) column.push_back(rt.at({k, col}));
      auto [nv, ni] = naive_sort_row(column, desc);
      for (int64_t k = 0; k < 9; ++k) {
        CHECK(sv.at({k, col}) == nv[size_t(k)]);
        CHECK(int64_t(si.at({k, col})) == ni[size_t(k)]);
      }
    }
  }
  // Long rows with few distinct values: std::sort would reorder ties here.
  Tensor big = uniform({3, 300}, 0, 3, g, DType::F32).to(DType::I64).to(DType::F32);
  for (bool desc : {false, true}) {
    Tensor bi = argsort(big, 1, desc);
    bool same = true;
    for (int64_t row = 0; row < 3; ++row) {
      D line;
      for (int64_t k = 0; k < 300; ++k) line.push_back(big.at({row, k}));
      I want = naive_sort_row(line, desc).second;
      for (int64_t k = 0; k < 300; ++k) same = same && int64_t(bi.at({row, k})) == want[size_t(k)];
    }
    CHECK(same);
  }
  Tensor h = from_vector<float>({0.5f, -1.f, 2.f}, {3}, DType::BF16);
  CHECK(iv(argsort(h)) == I{1, 0, 2});
  CHECK(sort(h).first.dtype() == DType::BF16);
}

TEST_CASE("core.index: topk agrees with sort and breaks ties to the lower index") {
  Tensor x = f64({4, 7, 1, 7, 3, 4}, {6});
  auto [v, i] = topk(x, 3);
  CHECK(dv(v) == D{7, 7, 4});
  CHECK(iv(i) == I{1, 3, 0});
  auto [vs, is] = topk(x, 3, 0, false);
  CHECK(dv(vs) == D{1, 3, 4});
  CHECK(iv(is) == I{2, 4, 0});
  CHECK(iv(topk(x, 3, 0, true, false).second) == I{0, 1, 3});  // unsorted: index order
  CHECK(topk(x, 0).first.shape() == Shape{0});
  Generator g(6);
  Tensor r = uniform({5, 30}, -1, 1, g, DType::F64);
  for (bool largest : {true, false}) {
    auto [tv, ti] = topk(r, 8, 1, largest);
    auto [sv, si] = sort(r, 1, largest);
    CHECK(dv(tv) == dv(slice(sv, 1, 0, 8)));
    CHECK(iv(ti) == iv(slice(si, 1, 0, 8)));
  }
  CHECK_THROWS_WITH(topk(x, 7), Contains("[topk] k: got 7, expected in [0, 6] for axis 0"));
}

TEST_CASE("core.index: repeat, tile, flip and cumsum values") {
  Tensor x = f64({1, 2, 3}, {3});
  Tensor r = repeat(x, {2, 2});
  CHECK(r.shape() == Shape{2, 6});
  CHECK(dv(r) == D{1, 2, 3, 1, 2, 3, 1, 2, 3, 1, 2, 3});
  Tensor m = f64({1, 2, 3, 4}, {2, 2});
  CHECK(dv(repeat(m, {2, 1})) == D{1, 2, 3, 4, 1, 2, 3, 4});
  CHECK(dv(repeat(m, {1, 2})) == D{1, 2, 1, 2, 3, 4, 3, 4});
  Tensor same = repeat(m, {1, 1});
  CHECK(same.storage() != m.storage());
  CHECK(tile(m, {2}).shape() == Shape{2, 4});
  CHECK(repeat(m, {0, 1}).shape() == Shape{0, 2});
  CHECK(dv(flip(m, {0})) == D{3, 4, 1, 2});
  CHECK(dv(flip(m, {0, -1})) == D{4, 3, 2, 1});
  CHECK(dv(flip(transpose(m, 0, 1), {1})) == D{3, 1, 4, 2});
  CHECK(iv(flip(i64({1, 2, 3}, {3}), {0})) == I{3, 2, 1});
  CHECK(dv(cumsum(m, 0)) == D{1, 2, 4, 6});
  CHECK(dv(cumsum(m, 1)) == D{1, 3, 3, 7});
  CHECK(dv(cumsum(transpose(m, 0, 1), 1)) == D{1, 4, 2, 6});
  Tensor ci = cumsum(from_vector<int32_t>({1, 2, 3}, {3}, DType::I32), 0);
  CHECK(ci.dtype() == DType::I64);
  CHECK(iv(ci) == I{1, 3, 6});
  CHECK(iv(cumsum(gt(f64({1, -1, 1}, {3}), 0.0), 0)) == I{1, 1, 2});
  CHECK(dv(cumsum(scalar(4.0, DType::F64), 0)) == D{4});
  CHECK_THROWS_WITH(flip(m, {0, 0}), Contains("[flip] axis 0 repeated"));
  CHECK_THROWS_WITH(repeat(m, {2}), Contains("[repeat] reps length: got 1"));
}

// ---------------------------------------------------------------------------------------------
// Gradient checks. Views (transposes, slices, broadcasts) are built inside the lambdas so the
// strided paths are the ones differentiated.

TEST_CASE("core.index: gradient checks of concat, stack, split and chunk") {
  Tensor a = rand64({2, 3}, 31), b = rand64({3, 4}, 32), c = rand64({3}, 33);
  CHECK_GRAD([](const V& v) { return concat({v[0], transpose(v[1], 0, 1)}, 0); }, {a, b});
  CHECK_GRAD([](const V& v) { return concat({v[0], expand(v[2], {2, 3}), v[0]}, 1); }, {a, b, c});
  CHECK_GRAD([](const V& v) { return stack({v[0], transpose(slice(v[1], 1, 0, 2), 0, 1)}, 1); }, {a, b});
  CHECK_GRAD(
      [](const V& v) {
        auto p = split(transpose(v[1], 0, 1), 3, 0);  // pieces of 3 and 1 rows
        return add(mul(p[0], 2.0), sum(p[1], {0}, true));
      },
      {a, b});
  CHECK_GRAD(
      [](const V& v) {
        auto p = chunk(v[1], 2, 1);
        return mul(p[0], p[1]);
      },
      {a, b});
  CHECK_GRAD(
      [](const V& v) {
        auto p = split(v[1], I{1, 0, 3}, 1);
        return mul(p[0], p[2]);
      },
      {a, b});
  CHECK_GRAD([](const V& v) { return mul(unbind(v[0], 1)[2], unbind(v[0], 1)[0]); }, {a});
}

TEST_CASE("core.index: gradient checks of pad in every mode") {
  Tensor x = rand64({2, 3, 4}, 41);
  CHECK_GRAD([](const V& v) { return pad(transpose(v[0], 1, 2), {1, 2, -1, 1}, 0.5); }, {x});
  CHECK_GRAD([](const V& v) { return pad(v[0], {-2, 3}); }, {x});
  CHECK_GRAD([](const V& v) { return pad(transpose(v[0], 1, 2), {2, 1, 1, 2}, PadMode::Reflect); }, {x});
  CHECK_GRAD([](const V& v) { return pad(v[0], {3, 1, 0, 2}, PadMode::Replicate); }, {x});
  CHECK_GRAD([](const V& v) { return pad(slice(v[0], 2, 0, 4, 2), {2, 1}, PadMode::Circular); }, {x});
}

TEST_CASE("core.index: gradient checks of gather, index_select, scatter_add, index_add") {
  Tensor x = rand64({3, 4}, 51), s = rand64({2, 5}, 52), c = rand64({4}, 53);
  Tensor gi = i64({2, 0, 0, 1, 1, 1, 0, 2}, {4, 2});  // for x^T [4, 3], dim 1, duplicates included
  CHECK_GRAD([gi](const V& v) { return gather(transpose(v[0], 0, 1), 1, gi); }, {x});
  CHECK_GRAD([gi](const V& v) { return gather(expand(v[2], {3, 4}), 1, transpose(gi, 0, 1)); }, {x, s, c});
  Tensor si = i64({3, 1, 3, 0, 2, 3}, {6});
  CHECK_GRAD([si](const V& v) { return index_select(transpose(v[0], 0, 1), 0, si); }, {x});
  // index [2, 3] smaller than src [2, 5]: src columns 3 and 4 get zero gradient.
  Tensor ti = i64({0, 2, 2, 1, 1, 0}, {2, 3});
  CHECK_GRAD([ti](const V& v) { return scatter_add(v[0], 0, ti, v[1]); }, {x, s});
  CHECK_GRAD([ti](const V& v) { return scatter_add(slice(v[0], 1, 0, 4, 1), 1, ti, mul(v[1], v[1])); },
             {x, s});
  Tensor ai = i64({1, 1, 0, 2, 1}, {5});
  Tensor w = rand64({5, 3}, 54);
  CHECK_GRAD([ai](const V& v) { return index_add(v[0], 1, ai, transpose(v[1], 0, 1)); }, {x, w});
  CHECK_GRAD([ai](const V& v) { return index_add(transpose(v[0], 0, 1), 0, ai, v[1]); }, {x, w});
}

TEST_CASE("core.index: gradient checks of scatter_mean, sort, topk") {
  Tensor src = rand64({6, 2, 3}, 61);
  Tensor idx = i64({3, 0, 3, 3, 1, 0}, {6});  // slot 2 stays empty
  CHECK_GRAD([idx](const V& v) { return scatter_mean(v[0], idx, 5); }, {src});
  CHECK_GRAD([idx](const V& v) { return scatter_mean(permute(v[0], {2, 1, 0}), slice(idx, 0, 0, 3), 4); },
             {src});
  Tensor x = rand64({4, 5}, 62);
  CHECK_GRAD([](const V& v) { return sort(v[0], 1).first; }, {x});
  CHECK_GRAD([](const V& v) { return sort(transpose(v[0], 0, 1), 1, true).first; }, {x});
  CHECK_GRAD([](const V& v) { return topk(v[0], 2, 0).first; }, {x});
  CHECK_GRAD([](const V& v) { return topk(transpose(v[0], 0, 1), 3, -1, false, false).first; }, {x});
}

TEST_CASE("core.index: gradient checks of repeat, tile, flip, cumsum") {
  Tensor x = rand64({2, 3}, 71), c = rand64({3}, 72);
  CHECK_GRAD([](const V& v) { return repeat(transpose(v[0], 0, 1), {2, 1, 3}); }, {x});
  CHECK_GRAD([](const V& v) { return tile(expand(v[1], {2, 3}), {2}); }, {x, c});
  CHECK_GRAD([](const V& v) { return flip(transpose(v[0], 0, 1), {0, 1}); }, {x});
  CHECK_GRAD([](const V& v) { return cumsum(transpose(v[0], 0, 1), 0); }, {x});
  CHECK_GRAD([](const V& v) { return cumsum(mul(v[0], v[0]), -1); }, {x});
  CHECK_GRAD([](const V& v) { return cumsum(cumsum(expand(v[1], {2, 3}), 1), 0); }, {x, c});
}
