#pragma once
// Quaternions in the last axis, [..., 4], stored (x, y, z, w) as glTF does. The reference code and
// its fixtures use (w, x, y, z); convert at the boundary with quat_from_wxyz / quat_to_wxyz.
// Binary ops broadcast the leading axes. Everything is differentiable in f32/f64.
#include "core/tensor.h"

namespace pup {

Tensor quat_from_wxyz(const Tensor& q);  // (w,x,y,z) -> (x,y,z,w)
Tensor quat_to_wxyz(const Tensor& q);    // (x,y,z,w) -> (w,x,y,z)
Tensor quat_identity(const Shape& lead, DType t = DType::F32);  // lead + [4], (0,0,0,1)

// Hamilton product a b (apply b first, then a, when rotating).
Tensor quat_mul(const Tensor& a, const Tensor& b);
Tensor quat_conjugate(const Tensor& q);
// conj(q) / max(|q|, eps)^2: the exact inverse of any non-zero quaternion; zero stays zero.
Tensor quat_inverse(const Tensor& q, double eps = 1e-8);
// q / max(|q|, eps), the reference's clamp of the norm at 1e-8 (so a zero quaternion stays zero).
Tensor quat_normalize(const Tensor& q, double eps = 1e-8);
// v [..., 3] rotated by a unit quaternion: v + 2w (u x v) + 2 u x (u x v), u = (x, y, z).
// q is not normalised here (the reference normalises first where it needs to).
Tensor quat_rotate(const Tensor& q, const Tensor& v);
// [..., 3, 3] rotation matrix (column vectors: R v == quat_rotate(q, v)) of normalize(q); a zero
// quaternion gives the identity, as in the reference.
Tensor quat_to_matrix(const Tensor& q);
// Unit quaternion of a rotation matrix [..., 3, 3], with w >= 0. The branch with the largest of
// (trace, m00, m11, m22) is used, so the square root never sees a small argument near 180 degrees.
Tensor quat_from_matrix(const Tensor& m);
// [..., 3]: half-angle times axis, the reference quat_log: q and -q give the same result (q is
// flipped to w >= 0 first) and the norm of q does not matter. log(identity) = 0.
Tensor quat_log(const Tensor& q);
// Inverse of quat_log for |r| < pi/2: (sin|r| r/|r|, cos|r|), a unit quaternion with w >= 0 there.
Tensor quat_exp(const Tensor& r);
// [...]: rotation angle between unit quaternions, 2 acos(|<a, b>|) with the dot clamped to
// [-1 + 1e-6, 1 - 1e-6] as the reference geodesic loss does (finite gradient at equal inputs).
Tensor quat_angle(const Tensor& a, const Tensor& b);
// Spherical interpolation of unit quaternions along the shorter arc (b is flipped when <a,b> < 0);
// t broadcasts against the leading axes. Nearly parallel inputs fall back to normalised lerp.
Tensor quat_slerp(const Tensor& a, const Tensor& b, const Tensor& t);
Tensor quat_slerp(const Tensor& a, const Tensor& b, double t);

}  // namespace pup
