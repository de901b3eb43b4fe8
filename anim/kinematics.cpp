#include "anim/kinematics.h"

#include <cmath>
#include <deque>
#include <memory>
#include <tuple>

#include "anim/vec_math.h"
#include "core/autograd.h"
#include "core/ops/elementwise.h"
#include "core/ops/index.h"
#include "core/ops/linalg.h"
#include "core/ops/quat.h"
#include "core/ops/reduce.h"
#include "core/ops/view.h"

namespace pup::anim {

namespace {

using Doubles = std::shared_ptr<const std::vector<double>>;

void check_float(const Tensor& x, const char* where, const char* what) {
  PUP_CHECK(x.defined(), where, what, ": undefined tensor");
  PUP_CHECK(is_compute_float(x.dtype()), where, what, " dtype: got ", dtype_name(x.dtype()),
            ", expected f32 or f64");
}

void check_shape(const Tensor& x, const Shape& s, const char* where, const char* what) {
  PUP_CHECK(x.shape() == s, where, what, " shape: got ", shape_str(x.shape()), ", expected ",
            shape_str(s));
}

Doubles doubles(const Tensor& x) { return std::make_shared<const std::vector<double>>(x.to_vector<double>()); }

// One frame of the reference FK: global quaternions g [J*4] and positions x [J*3].
void fk_frame(const Kinematics& k, const double* q, double* g, double* x) {
  const int32_t r = k.root;
  for (int i = 0; i < 4; ++i) g[4 * r + i] = q[4 * r + i];
  for (int i = 0; i < 3; ++i) x[3 * r + i] = k.rest_offsets[size_t(3 * r + i)];
  for (size_t n = 1; n < k.order.size(); ++n) {
    const int32_t c = k.order[n], p = k.parents[size_t(c)];
    vm::qmul(g + 4 * p, q + 4 * c, g + 4 * c);
    double rot[3];
    vm::qrot(g + 4 * p, k.rest_offsets.data() + 3 * c, rot);
    for (int i = 0; i < 3; ++i) x[3 * c + i] = x[3 * p + i] + rot[i];
  }
}

const double kIdentity3[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};

}  // namespace

// ---- Rest pose ------------------------------------------------------------------------------

Kinematics make_kinematics(const std::vector<int32_t>& parents, const Tensor& joints_rest) {
  const char* where = "anim.make_kinematics";
  const int32_t J = int32_t(parents.size());
  PUP_CHECK(J > 0, where, "no joints");
  check_float(joints_rest, where, "joints_rest");
  check_shape(joints_rest, {J, 3}, where, "joints_rest");
  Kinematics k;
  k.parents = parents;
  std::vector<std::vector<int32_t>> kids(static_cast<size_t>(J));
  for (int32_t j = 0; j < J; ++j) {
    int32_t p = parents[size_t(j)];
    PUP_CHECK(p >= -1 && p < J && p != j, where, "joint ", j, " parent: got ", p,
              ", expected -1 or another joint index below ", J);
    if (p < 0) {
      PUP_CHECK(k.root < 0, where, "root count: got joints ", k.root, " and ", j,
                " without parent, expected one root");
      k.root = j;
    } else {
      kids[size_t(p)].push_back(j);
    }
  }
  PUP_CHECK(k.root >= 0, where, "no root joint (every joint has a parent)");
  std::deque<int32_t> queue{k.root};
  while (!queue.empty()) {
    int32_t j = queue.front();
    queue.pop_front();
    k.order.push_back(j);
    for (int32_t c : kids[size_t(j)]) queue.push_back(c);
  }
  PUP_CHECK(int32_t(k.order.size()) == J, where, "joints unreachable from the root: got ",
            J - int32_t(k.order.size()), ", expected 0 (the skeleton must be one tree)");
  k.rest_joints = joints_rest.to_vector<double>();
  k.rest_offsets = k.rest_joints;
  for (int32_t j = 0; j < J; ++j) {
    int32_t p = parents[size_t(j)];
    if (p < 0) continue;
    for (int i = 0; i < 3; ++i)
      k.rest_offsets[size_t(3 * j + i)] = k.rest_joints[size_t(3 * j + i)] - k.rest_joints[size_t(3 * p + i)];
  }
  return k;
}

Kinematics make_kinematics(const rig::Skeleton& s) {
  std::vector<float> p;
  for (const auto& j : s.joints) p.insert(p.end(), j.begin(), j.end());
  return make_kinematics(s.parents, from_vector<float>(p, {s.num_joints(), 3}));
}

Tensor rest_local_positions(const Kinematics& k, DType t) {
  return from_vector<double>(k.rest_offsets, {k.num_joints(), 3}, t);
}

Tensor bind_matrices_inv(const Kinematics& k, DType t) {
  const int32_t J = k.num_joints();
  std::vector<double> m(size_t(J) * 16, 0.0);
  for (int32_t j = 0; j < J; ++j) {
    double* b = m.data() + 16 * j;
    b[0] = b[5] = b[10] = b[15] = 1;
    for (int i = 0; i < 3; ++i) b[4 * i + 3] = -k.rest_joints[size_t(3 * j + i)];
  }
  return from_vector<double>(m, {J, 4, 4}, t);
}

Tensor rigid_transforms(const Tensor& q, const Tensor& t) {
  const char* where = "anim.rigid_transforms";
  PUP_CHECK(q.dim() >= 1 && q.size(-1) == 4 && t.dim() >= 1 && t.size(-1) == 3, where,
            "shapes: got ", shape_str(q.shape()), " and ", shape_str(t.shape()),
            ", expected [..., 4] and [..., 3]");
  Tensor R = quat_to_matrix(q);                               // [..., 3, 3]
  Tensor top = concat({R, unsqueeze(t, -1)}, -1);              // [..., 3, 4]
  Shape lead(top.shape().begin(), top.shape().end() - 2);
  Shape one = lead;
  one.push_back(1);
  one.push_back(4);
  Tensor row = from_vector<double>({0, 0, 0, 1}, {1, 4}, q.dtype());
  return concat({top, expand(row, one)}, -2);
}

// ---- Forward kinematics -----------------------------------------------------------------------

std::pair<Tensor, Tensor> forward_kinematics(const Kinematics& k, const Tensor& local_quats) {
  const char* where = "anim.forward_kinematics";
  check_float(local_quats, where, "local_quats");
  const int32_t J = k.num_joints();
  PUP_CHECK(local_quats.dim() == 3 && local_quats.size(1) == J && local_quats.size(2) == 4, where,
            "local_quats shape: got ", shape_str(local_quats.shape()), ", expected [T, ", J, ", 4]");
  const int64_t T = local_quats.size(0);
  Tensor offsets = rest_local_positions(k, local_quats.dtype());
  std::vector<Tensor> g(static_cast<size_t>(J)), x(static_cast<size_t>(J));
  const int32_t r = k.root;
  g[size_t(r)] = select(local_quats, 1, r);
  x[size_t(r)] = expand(unsqueeze(select(offsets, 0, r), 0), {T, 3});
  for (size_t n = 1; n < k.order.size(); ++n) {
    const int32_t c = k.order[n], p = k.parents[size_t(c)];
    g[size_t(c)] = quat_mul(g[size_t(p)], select(local_quats, 1, c));
    x[size_t(c)] = add(quat_rotate(g[size_t(p)], unsqueeze(select(offsets, 0, c), 0)), x[size_t(p)]);
  }
  return {stack(g, 1), stack(x, 1)};
}

Tensor joint_transforms_composite(const Kinematics& k, const Tensor& local_quats,
                                  const Tensor& root_quat, const Tensor& root_trans) {
  auto [g, x] = forward_kinematics(k, local_quats);
  Tensor G = rigid_transforms(g, x);
  if (!root_quat.defined() && !root_trans.defined()) return G;
  const int64_t T = local_quats.size(0);
  Tensor rq = root_quat.defined() ? root_quat : quat_identity({T}, local_quats.dtype());
  Tensor rt = root_trans.defined() ? root_trans : zeros({T, 3}, local_quats.dtype());
  return matmul(unsqueeze(rigid_transforms(rq, rt), 1), G);
}

Tensor joint_transforms(const Kinematics& k, const Tensor& local_quats, const Tensor& root_quat,
                        const Tensor& root_trans) {
  const char* where = "anim.joint_transforms";
  check_float(local_quats, where, "local_quats");
  const int32_t J = k.num_joints();
  PUP_CHECK(local_quats.dim() == 3 && local_quats.size(1) == J && local_quats.size(2) == 4, where,
            "local_quats shape: got ", shape_str(local_quats.shape()), ", expected [T, ", J, ", 4]");
  const int64_t T = local_quats.size(0);
  const DType dt = local_quats.dtype();
  const bool has_rq = root_quat.defined(), has_rt = root_trans.defined();
  if (has_rq) {
    check_float(root_quat, where, "root_quat");
    check_shape(root_quat, {T, 4}, where, "root_quat");
    PUP_CHECK(root_quat.dtype() == dt, where, "root_quat dtype: got ", dtype_name(root_quat.dtype()),
              ", expected ", dtype_name(dt));
  }
  if (has_rt) {
    check_float(root_trans, where, "root_trans");
    check_shape(root_trans, {T, 3}, where, "root_trans");
    PUP_CHECK(root_trans.dtype() == dt, where, "root_trans dtype: got ",
              dtype_name(root_trans.dtype()), ", expected ", dtype_name(dt));
  }
  Doubles q = doubles(local_quats);
  Doubles rq = has_rq ? doubles(root_quat) : nullptr;
  Doubles rt = has_rt ? doubles(root_trans) : nullptr;
  std::vector<double> out(size_t(T * J * 16));
#pragma omp parallel for schedule(static) if (T * J > 256)
  for (int64_t t = 0; t < T; ++t) {
    std::vector<double> g(size_t(J) * 4), x(size_t(J) * 3);
    fk_frame(k, q->data() + t * J * 4, g.data(), x.data());
    double A[9];
    if (has_rq) vm::qmatrix(rq->data() + 4 * t, A);
    else std::copy(kIdentity3, kIdentity3 + 9, A);
    const double* tr = has_rt ? rt->data() + 3 * t : nullptr;
    for (int32_t j = 0; j < J; ++j) {
      double M[9], AM[9], ax[3];
      vm::qmatrix(g.data() + 4 * j, M);
      vm::mat3_mul(A, M, AM);
      vm::mat3_vec(A, x.data() + 3 * j, ax);
      double* o = out.data() + (t * J + j) * 16;
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) o[4 * r + c] = AM[3 * r + c];
        o[4 * r + 3] = ax[r] + (tr ? tr[r] : 0.0);
      }
      o[12] = o[13] = o[14] = 0;
      o[15] = 1;
    }
  }
  Tensor result = from_vector<double>(out, {T, J, 4, 4}, dt);
  std::vector<Tensor> inputs{local_quats};
  if (has_rq) inputs.push_back(root_quat);
  if (has_rt) inputs.push_back(root_trans);
  if (needs_grad(inputs)) {
    attach(result, "anim.joint_transforms", inputs,
           [k, q, rq, rt, T, J, dt, has_rq, has_rt](const Tensor& gout) -> std::vector<Tensor> {
             std::vector<double> G = gout.to_vector<double>();
             std::vector<double> dq(size_t(T * J * 4), 0.0), drq(has_rq ? size_t(T * 4) : 0, 0.0),
                 drt(has_rt ? size_t(T * 3) : 0, 0.0);
#pragma omp parallel for schedule(static) if (T * J > 256)
             for (int64_t t = 0; t < T; ++t) {
               const double* qt = q->data() + t * J * 4;
               std::vector<double> g(size_t(J) * 4), x(size_t(J) * 3);
               std::vector<double> dg(size_t(J) * 4, 0.0), dx(size_t(J) * 3, 0.0);
               fk_frame(k, qt, g.data(), x.data());
               double A[9], dA[9] = {}, dtr[3] = {};
               if (has_rq) vm::qmatrix(rq->data() + 4 * t, A);
               else std::copy(kIdentity3, kIdentity3 + 9, A);
               for (int32_t j = 0; j < J; ++j) {
                 const double* Gj = G.data() + (t * J + j) * 16;
                 double M[9], D[9], dTr[3], dM[9];
                 vm::qmatrix(g.data() + 4 * j, M);
                 for (int r = 0; r < 3; ++r) {
                   for (int c = 0; c < 3; ++c) D[3 * r + c] = Gj[4 * r + c];
                   dTr[r] = Gj[4 * r + 3];
                   dtr[r] += dTr[r];
                 }
                 // out = [A M | A x + tr]: dA = D M^T + dTr x^T, dM = A^T D, dx = A^T dTr.
                 for (int r = 0; r < 3; ++r)
                   for (int c = 0; c < 3; ++c) {
                     double s = dTr[r] * x[size_t(3 * j + c)], m = 0;
                     for (int e = 0; e < 3; ++e) {
                       s += D[3 * r + e] * M[3 * c + e];
                       m += A[3 * e + r] * D[3 * e + c];
                     }
                     dA[3 * r + c] += s;
                     dM[3 * r + c] = m;
                   }
                 vm::mat3_tvec(A, dTr, dx.data() + 3 * j);
                 vm::qmatrix_backward(g.data() + 4 * j, dM, dg.data() + 4 * j);
               }
               // Children before parents, so each dg / dx is complete when it is passed up.
               double* dqt = dq.data() + t * J * 4;
               for (size_t n = k.order.size(); n-- > 1;) {
                 const int32_t c = k.order[n], p = k.parents[size_t(c)];
                 for (int i = 0; i < 3; ++i) dx[size_t(3 * p + i)] += dx[size_t(3 * c + i)];
                 vm::qrot_backward(g.data() + 4 * p, k.rest_offsets.data() + 3 * c, dx.data() + 3 * c,
                                   dg.data() + 4 * p, nullptr);
                 vm::qmul_backward(g.data() + 4 * p, qt + 4 * c, dg.data() + 4 * c, dg.data() + 4 * p,
                                   dqt + 4 * c);
               }
               for (int i = 0; i < 4; ++i) dqt[4 * k.root + i] += dg[size_t(4 * k.root + i)];
               if (has_rq) vm::qmatrix_backward(rq->data() + 4 * t, dA, drq.data() + 4 * t);
               if (has_rt)
                 for (int i = 0; i < 3; ++i) drt[size_t(3 * t + i)] = dtr[i];
             }
             std::vector<Tensor> grads{from_vector<double>(dq, {T, J, 4}, dt)};
             if (has_rq) grads.push_back(from_vector<double>(drq, {T, 4}, dt));
             if (has_rt) grads.push_back(from_vector<double>(drt, {T, 3}, dt));
             return grads;
           });
  }
  return result;
}

Tensor joint_positions(const Tensor& transforms) {
  PUP_CHECK(transforms.dim() >= 2 && transforms.size(-1) == 4 && transforms.size(-2) == 4,
            "anim.joint_positions", "shape: got ", shape_str(transforms.shape()),
            ", expected [..., 4, 4]");
  return slice(select(transforms, -1, 3), -1, 0, 3);
}

// ---- Linear blend skinning ------------------------------------------------------------------

Tensor linear_blend_skinning_composite(const Tensor& transforms, const Tensor& bind_inv,
                                       const Tensor& weights, const Tensor& vertices) {
  const int64_t T = transforms.size(0), J = transforms.size(1), V = vertices.size(0);
  Tensor S = matmul(transforms, unsqueeze(bind_inv, 0));                     // [T, J, 4, 4]
  Tensor blended = reshape(matmul(weights, reshape(S, {T, J, 16})), {T, V, 4, 4});
  Tensor vh = unsqueeze(concat({vertices, ones({V, 1}, vertices.dtype())}, 1), -1);  // [V, 4, 1]
  return slice(squeeze(matmul(blended, vh), -1), -1, 0, 3);
}

Tensor linear_blend_skinning(const Tensor& transforms, const Tensor& bind_inv, const Tensor& weights,
                             const Tensor& vertices) {
  const char* where = "anim.linear_blend_skinning";
  check_float(transforms, where, "transforms");
  check_float(bind_inv, where, "bind_inv");
  check_float(weights, where, "weights");
  check_float(vertices, where, "vertices");
  PUP_CHECK(transforms.dim() == 4 && transforms.size(2) == 4 && transforms.size(3) == 4, where,
            "transforms shape: got ", shape_str(transforms.shape()), ", expected [T, J, 4, 4]");
  const int64_t T = transforms.size(0), J = transforms.size(1);
  PUP_CHECK(vertices.dim() == 2 && vertices.size(1) == 3, where, "vertices shape: got ",
            shape_str(vertices.shape()), ", expected [V, 3]");
  const int64_t V = vertices.size(0);
  check_shape(bind_inv, {J, 4, 4}, where, "bind_inv");
  check_shape(weights, {V, J}, where, "weights");
  const DType dt = transforms.dtype();
  for (const Tensor* x : {&bind_inv, &weights, &vertices})
    PUP_CHECK(x->dtype() == dt, where, "dtype mismatch: got ", dtype_name(x->dtype()), ", expected ",
              dtype_name(dt), " like the transforms");
  PUP_CHECK(!bind_inv.requires_grad() || !grad_enabled(), where,
            "bind_inv requires grad: the inverse bind matrices are constants here");

  Doubles W = doubles(weights), P = doubles(vertices);
  std::vector<double> B = bind_inv.to_vector<double>(), Gv = transforms.to_vector<double>();
  // Skinning matrices S = G[:3] B, 3x4 per (frame, joint).
  auto S = std::make_shared<std::vector<double>>(size_t(T * J * 12));
  for (int64_t tj = 0; tj < T * J; ++tj) {
    const double* g = Gv.data() + tj * 16;
    const double* b = B.data() + (tj % J) * 16;
    double* s = S->data() + tj * 12;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c)
        s[4 * r + c] = g[4 * r] * b[c] + g[4 * r + 1] * b[4 + c] + g[4 * r + 2] * b[8 + c] + g[4 * r + 3] * b[12 + c];
  }
  // Non-zero influences per vertex (CSR): most vertices have a handful of the J joints.
  auto start = std::make_shared<std::vector<int64_t>>(size_t(V + 1), 0);
  auto nz = std::make_shared<std::vector<int32_t>>();
  for (int64_t v = 0; v < V; ++v) {
    for (int64_t j = 0; j < J; ++j)
      if ((*W)[size_t(v * J + j)] != 0) nz->push_back(int32_t(j));
    (*start)[size_t(v + 1)] = int64_t(nz->size());
  }
  std::vector<double> out(size_t(T * V * 3));
#pragma omp parallel for schedule(static) if (T * V > 4096)
  for (int64_t tv = 0; tv < T * V; ++tv) {
    const int64_t t = tv / V, v = tv % V;
    const double* p = P->data() + 3 * v;
    double acc[3] = {0, 0, 0};
    for (int64_t e = (*start)[size_t(v)]; e < (*start)[size_t(v + 1)]; ++e) {
      const int32_t j = (*nz)[size_t(e)];
      const double w = (*W)[size_t(v * J + j)];
      const double* s = S->data() + (t * J + j) * 12;
      for (int r = 0; r < 3; ++r) acc[r] += w * (s[4 * r] * p[0] + s[4 * r + 1] * p[1] + s[4 * r + 2] * p[2] + s[4 * r + 3]);
    }
    for (int r = 0; r < 3; ++r) out[size_t(tv * 3 + r)] = acc[r];
  }
  Tensor result = from_vector<double>(out, {T, V, 3}, dt);
  if (needs_grad({transforms, weights, vertices})) {
    auto Bp = std::make_shared<const std::vector<double>>(std::move(B));
    const bool gG = transforms.requires_grad(), gW = weights.requires_grad(), gP = vertices.requires_grad();
    attach(result, "anim.linear_blend_skinning", {transforms, weights, vertices},
           [S, Bp, W, P, start, nz, T, J, V, dt, gG, gW, gP](const Tensor& gout) -> std::vector<Tensor> {
             std::vector<double> g = gout.to_vector<double>();
             std::vector<Tensor> grads(3);
             if (gG) {
               std::vector<double> dG(size_t(T * J * 16), 0.0);
               // One frame per iteration: the sum over vertices runs in a fixed order.
#pragma omp parallel for schedule(static) if (T * V > 4096)
               for (int64_t t = 0; t < T; ++t) {
                 std::vector<double> dS(size_t(J) * 12, 0.0);
                 for (int64_t v = 0; v < V; ++v) {
                   const double* gv = g.data() + (t * V + v) * 3;
                   const double* p = P->data() + 3 * v;
                   const double ph[4] = {p[0], p[1], p[2], 1.0};
                   for (int64_t e = (*start)[size_t(v)]; e < (*start)[size_t(v + 1)]; ++e) {
                     const int32_t j = (*nz)[size_t(e)];
                     const double w = (*W)[size_t(v * J + j)];
                     double* ds = dS.data() + 12 * j;
                     for (int r = 0; r < 3; ++r)
                       for (int c = 0; c < 4; ++c) ds[4 * r + c] += w * gv[r] * ph[c];
                   }
                 }
                 for (int64_t j = 0; j < J; ++j) {
                   const double* ds = dS.data() + 12 * j;
                   const double* b = Bp->data() + 16 * j;
                   double* dg = dG.data() + (t * J + j) * 16;
                   for (int r = 0; r < 3; ++r)
                     for (int c = 0; c < 4; ++c)
                       dg[4 * r + c] = ds[4 * r] * b[4 * c] + ds[4 * r + 1] * b[4 * c + 1] +
                                       ds[4 * r + 2] * b[4 * c + 2] + ds[4 * r + 3] * b[4 * c + 3];
                 }
               }
               grads[0] = from_vector<double>(dG, {T, J, 4, 4}, dt);
             }
             if (gW || gP) {
               std::vector<double> dW(gW ? size_t(V * J) : 0, 0.0), dP(gP ? size_t(V * 3) : 0, 0.0);
#pragma omp parallel for schedule(static) if (T * V > 4096)
               for (int64_t v = 0; v < V; ++v) {
                 const double* p = P->data() + 3 * v;
                 for (int64_t t = 0; t < T; ++t) {
                   const double* gv = g.data() + (t * V + v) * 3;
                   if (gW)
                     for (int64_t j = 0; j < J; ++j) {
                       const double* s = S->data() + (t * J + j) * 12;
                       double d = 0;
                       for (int r = 0; r < 3; ++r)
                         d += gv[r] * (s[4 * r] * p[0] + s[4 * r + 1] * p[1] + s[4 * r + 2] * p[2] + s[4 * r + 3]);
                       dW[size_t(v * J + j)] += d;
                     }
                   if (gP)
                     for (int64_t e = (*start)[size_t(v)]; e < (*start)[size_t(v + 1)]; ++e) {
                       const int32_t j = (*nz)[size_t(e)];
                       const double w = (*W)[size_t(v * J + j)];
                       const double* s = S->data() + (t * J + j) * 12;
                       for (int c = 0; c < 3; ++c)
                         dP[size_t(3 * v + c)] += w * (s[c] * gv[0] + s[4 + c] * gv[1] + s[8 + c] * gv[2]);
                     }
                 }
               }
               if (gW) grads[1] = from_vector<double>(dW, {V, J}, dt);
               if (gP) grads[2] = from_vector<double>(dP, {V, 3}, dt);
             }
             return grads;
           });
  }
  return result;
}

// ---- Regularisers -----------------------------------------------------------------------------

namespace {

constexpr double kLogEps = 1e-6;

struct LogParts {
  double raw, len, n[4], s, wc, h, scale, sign;
};

LogParts log_parts(const double* q) {
  LogParts p;
  p.raw = std::sqrt(vm::dot4(q, q));
  p.len = std::max(p.raw, kLogEps);
  for (int i = 0; i < 4; ++i) p.n[i] = q[i] / p.len;
  p.s = std::sqrt(vm::dot3(p.n, p.n));
  p.wc = std::clamp(p.n[3], -1 + kLogEps, 1 - kLogEps);
  p.h = std::acos(std::abs(p.wc));
  p.scale = p.s < kLogEps ? 1.0 : p.h / std::max(p.s, kLogEps);
  p.sign = p.n[3] >= 0 ? 1.0 : -1.0;
  return p;
}

}  // namespace

Tensor quat_log_reference(const Tensor& q) {
  const char* where = "anim.quat_log_reference";
  check_float(q, where, "q");
  PUP_CHECK(q.dim() >= 1 && q.size(-1) == 4, where, "shape: got ", shape_str(q.shape()),
            ", expected [..., 4]");
  const int64_t n = q.numel() / 4;
  Doubles in = doubles(q);
  std::vector<double> out(size_t(n * 3));
  for (int64_t r = 0; r < n; ++r) {
    LogParts p = log_parts(in->data() + 4 * r);
    for (int i = 0; i < 3; ++i) out[size_t(3 * r + i)] = p.sign * p.scale * p.n[i];
  }
  Shape os = q.shape();
  os.back() = 3;
  Tensor result = from_vector<double>(out, os, q.dtype());
  if (needs_grad({q})) {
    attach(result, where, {q}, [in, n, qs = q.shape(), dt = q.dtype()](const Tensor& gout) {
      std::vector<double> g = gout.to_vector<double>(), gq(size_t(n * 4));
      for (int64_t r = 0; r < n; ++r) {
        const double* gr = g.data() + 3 * r;
        LogParts p = log_parts(in->data() + 4 * r);
        double gn[4];
        for (int i = 0; i < 3; ++i) gn[i] = p.sign * p.scale * gr[i];
        gn[3] = 0;
        if (p.s >= kLogEps) {
          // scale = acos|clamp(w)| / |u|: through |u| and, inside the clamp range, through w.
          const double ug = vm::dot3(p.n, gr);
          for (int i = 0; i < 3; ++i) gn[i] += p.sign * ug * (-p.h / (p.s * p.s)) * p.n[i] / p.s;
          const double w = p.n[3];
          if (w >= -1 + kLogEps && w <= 1 - kLogEps && p.wc != 0) {
            const double dh = -1 / std::sqrt(1 - p.wc * p.wc) * (p.wc > 0 ? 1 : -1);
            gn[3] = p.sign * ug * dh / p.s;
          }
        }
        double* o = gq.data() + 4 * r;
        if (p.raw < kLogEps) {
          for (int i = 0; i < 4; ++i) o[i] = gn[i] / kLogEps;
        } else {
          const double ng = vm::dot4(p.n, gn);
          for (int i = 0; i < 4; ++i) o[i] = (gn[i] - p.n[i] * ng) / p.raw;
        }
      }
      return std::vector<Tensor>{from_vector<double>(gq, qs, dt)};
    });
  }
  return result;
}

Tensor geodesic_angle(const Tensor& a, const Tensor& b) {
  return quat_angle(quat_normalize(a, 1e-6), quat_normalize(b, 1e-6));
}

namespace {

// Frames 1.. and ..T-1 of a [T, ...] tensor.
Tensor next_frames(const Tensor& x) { return slice(x, 0, 1, x.size(0)); }
Tensor prev_frames(const Tensor& x) { return slice(x, 0, 0, x.size(0) - 1); }

void check_quats(const Tensor& q, const char* where) {
  check_float(q, where, "quats");
  PUP_CHECK(q.dim() == 3 && q.size(2) == 4, where, "quats shape: got ", shape_str(q.shape()),
            ", expected [T, J, 4]");
}

}  // namespace

Tensor rotation_smoothness(const Tensor& quats) {
  check_quats(quats, "anim.rotation_smoothness");
  if (quats.size(0) < 2) return zeros({}, quats.dtype());
  return mean(square(geodesic_angle(next_frames(quats), prev_frames(quats))));
}

Tensor rotation_acceleration(const Tensor& quats) {
  check_quats(quats, "anim.rotation_acceleration");
  if (quats.size(0) < 3) return zeros({}, quats.dtype());
  // The reference quat_inverse clamps |q|^2 at 1e-8, core's clamps at eps^2.
  Tensor omega = quat_log_reference(quat_mul(quat_inverse(prev_frames(quats), 1e-4), next_frames(quats)));
  return mean(square(sub(next_frames(omega), prev_frames(omega))));
}

Tensor joint_coherence(const Kinematics& k, const Tensor& quats) {
  check_quats(quats, "anim.joint_coherence");
  PUP_CHECK(quats.size(1) == k.num_joints(), "anim.joint_coherence", "joints: got ", quats.size(1),
            ", expected ", k.num_joints());
  std::vector<int64_t> child, parent;
  for (int32_t j = 0; j < k.num_joints(); ++j)
    if (k.parents[size_t(j)] >= 0) {
      child.push_back(j);
      parent.push_back(k.parents[size_t(j)]);
    }
  const int64_t T = quats.size(0);
  if (child.empty() || T < 2) return zeros({}, quats.dtype());
  Tensor qc = index_select(quats, 1, from_vector<int64_t>(child, {int64_t(child.size())}));
  Tensor qp = index_select(quats, 1, from_vector<int64_t>(parent, {int64_t(parent.size())}));
  Tensor rel = quat_mul(quat_inverse(qp, 1e-4), qc);
  // Sum over joints of a mean over (T-1) x 4 elements each: every joint has the same count.
  return div(sum(square(sub(next_frames(rel), prev_frames(rel)))), double((T - 1) * 4));
}

std::pair<Tensor, Tensor> root_motion(const Tensor& root_quats, const Tensor& root_trans) {
  const char* where = "anim.root_motion";
  check_float(root_quats, where, "root_quats");
  check_float(root_trans, where, "root_trans");
  PUP_CHECK(root_quats.dim() == 2 && root_quats.size(1) == 4 && root_trans.dim() == 2 &&
                root_trans.size(1) == 3 && root_quats.size(0) == root_trans.size(0),
            where, "shapes: got ", shape_str(root_quats.shape()), " and ", shape_str(root_trans.shape()),
            ", expected [T, 4] and [T, 3]");
  if (root_quats.size(0) < 2) return {zeros({}, root_trans.dtype()), zeros({}, root_quats.dtype())};
  Tensor pos = mean(square(sub(next_frames(root_trans), prev_frames(root_trans))));
  Tensor rot = mean(square(geodesic_angle(next_frames(root_quats), prev_frames(root_quats))));
  return {pos, rot};
}

Regularizers regularizers(const Kinematics& k, const Tensor& quats, const Tensor& root_quats,
                          const Tensor& root_trans) {
  Regularizers r;
  r.rot_smooth = rotation_smoothness(quats);
  r.rot_acc = rotation_acceleration(quats);
  r.coherence = joint_coherence(k, quats);
  std::tie(r.root_pos, r.root_quat) = root_motion(root_quats, root_trans);
  return r;
}

Tensor regularizer_total(const Regularizers& r, const RegularizerWeights& w) {
  Tensor smooth = add(r.rot_smooth, mul(r.rot_acc, 10.0));
  return add(add(mul(smooth, w.smooth), mul(r.coherence, w.coherence)),
             mul(add(r.root_pos, r.root_quat), w.root));
}

}  // namespace pup::anim
