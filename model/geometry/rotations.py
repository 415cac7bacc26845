"""Rotation math written once for numpy and torch: quaternions, matrices, 6-D, angle-axis, Euler.

Conventions: quaternions (..., 4) are w, x, y, z, Hamilton product, active (v' = q v q*); matrices
(..., 3, 3) act on column vectors; Euler angles (..., 3) are radians in the order of the letters of a
BVH channel order, R = R_{order[0]} @ R_{order[1]} @ R_{order[2]}; 6-D is [R[:, 0], R[:, 1]]; scaled
angle-axis is axis * angle with angle in [0, pi]. Every function broadcasts over leading dims,
returns the kind of array it was given, and is differentiable in torch (gradients finite at zero
rotation: small-angle cases use a Taylor branch behind a double `where`).
"""

from __future__ import annotations

import math

import numpy as np

from gesturecast.model.core.arrays import Array, namespace
from gesturecast.model.core.errors import GesturecastError

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_EVEN_ORDERS = ("XYZ", "YZX", "ZXY")
_SMALL_ANGLE_SQ = 1e-8


def _check_last(x: Array, size: int, what: str) -> None:
    """Reject an array whose last axis is not `size` long (a programming mistake)."""
    if x.ndim == 0 or x.shape[-1] != size:
        raise ValueError(f"{what} must have shape (..., {size}), got {tuple(x.shape)}")


def _check_matrix(m: Array) -> None:
    """Reject an array that is not a stack of 3x3 matrices."""
    if m.ndim < 2 or tuple(m.shape[-2:]) != (3, 3):
        raise ValueError(f"rotation matrices must have shape (..., 3, 3), got {tuple(m.shape)}")


def _parse_order(order: str) -> tuple[int, int, int, int]:
    """Axis indices of a BVH channel order and its parity sign (+1 for cyclic XYZ, YZX, ZXY)."""
    if order not in EULER_ORDERS:
        raise GesturecastError(f"rotation order must be one of {', '.join(EULER_ORDERS)}; got {order!r}")
    i, j, k = ("XYZ".index(letter) for letter in order)
    return i, j, k, 1 if order in _EVEN_ORDERS else -1


def _dot(xp: type, a: Array, b: Array, keepdims: bool = False) -> Array:
    """Inner product over the last axis."""
    return xp.sum(a * b, -1, keepdims)


def _safe_normalize(xp: type, v: Array, eps: float = 1e-8) -> Array:
    """v / |v| over the last axis, v / eps below length eps: zero-length vectors stay zero with finite gradients."""
    return v / xp.sqrt(xp.clip(_dot(xp, v, v, keepdims=True), eps * eps))


def _from_parts(xp: type, w: Array, v: Array) -> Array:
    """A quaternion (..., 4) from a scalar part (...) and a vector part (..., 3), broadcasting."""
    return xp.stack([w, v[..., 0], v[..., 1], v[..., 2]], -1)


def _wrap_angle(xp: type, a: Array) -> Array:
    """Map angles in (-3 pi, 3 pi) to (-pi, pi]."""
    a = xp.where(a > math.pi, a - 2 * math.pi, a)
    return xp.where(a <= -math.pi, a + 2 * math.pi, a)


def quat_identity(shape: tuple[int, ...], like: Array | None = None) -> Array:
    """Identity quaternions of shape (*shape, 4), of `like`'s kind, dtype and device (numpy float64 if None)."""
    xp = namespace(like)
    q = xp.zeros(tuple(shape) + (4,), like)
    q[..., 0] = 1.0
    return q


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product a b (apply b, then a)."""
    xp = namespace(a, b)
    a, b = xp.asarrays(a, b)
    _check_last(a, 4, "quaternions")
    _check_last(b, 4, "quaternions")
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return xp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        -1,
    )


def quat_inv(q: Array) -> Array:
    """Inverse quaternion q* / |q|^2 (the conjugate for unit quaternions)."""
    xp = namespace(q)
    (q,) = xp.asarrays(q)
    _check_last(q, 4, "quaternions")
    return _from_parts(xp, q[..., 0], -q[..., 1:]) / _dot(xp, q, q, keepdims=True)


def quat_normalize(q: Array, eps: float = 1e-8) -> Array:
    """Unit quaternions q / max(|q|, eps)."""
    xp = namespace(q)
    (q,) = xp.asarrays(q)
    _check_last(q, 4, "quaternions")
    return _safe_normalize(xp, q, eps)


def quat_apply(q: Array, v: Array) -> Array:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4): q v q*."""
    xp = namespace(q, v)
    q, v = xp.asarrays(q, v)
    _check_last(q, 4, "quaternions")
    _check_last(v, 3, "vectors")
    u = q[..., 1:]
    t = 2.0 * xp.cross(u, v)
    return v + q[..., :1] * t + xp.cross(u, t)


def quat_slerp(a: Array, b: Array, t: Array | float) -> Array:
    """Spherical interpolation from a (t=0) to b (t=1) along the shorter arc; t is (...) or a scalar."""
    xp = namespace(a, b, t)
    a, b, t = xp.asarrays(a, b, t)
    _check_last(a, 4, "quaternions")
    _check_last(b, 4, "quaternions")
    t = t[..., None]
    d = _dot(xp, a, b, keepdims=True)
    b = xp.where(d < 0, -b, b)
    d = xp.abs(d)
    near = d > 1.0 - 1e-6
    omega = xp.acos(xp.where(near, 0.0, d))
    sin_omega = xp.sin(omega)
    s0 = xp.where(near, 1.0 - t, xp.sin((1.0 - t) * omega) / sin_omega)
    s1 = xp.where(near, t, xp.sin(t * omega) / sin_omega)
    return _safe_normalize(xp, s0 * a + s1 * b)


def _shepperd_map() -> tuple[np.ndarray, np.ndarray]:
    """The 4x4 matrix whose row r is 4 q_r q, flattened (16,), as a linear map of the 9 matrix entries plus a
    constant: coefficients (9, 16) and offsets (16,)."""
    # entries m00 m01 m02 m10 m11 m12 m20 m21 m22 are 0..8; each cell is the signed sum of a few of them
    cells = [
        "+0+4+8",
        "+7-5",
        "+2-6",
        "+3-1",
        "+7-5",
        "+0-4-8",
        "+3+1",
        "+2+6",
        "+2-6",
        "+3+1",
        "-0+4-8",
        "+7+5",
        "+3-1",
        "+2+6",
        "+7+5",
        "-0-4+8",
    ]
    coefficients = np.zeros((9, 16))
    for cell, terms in enumerate(cells):
        for sign, entry in zip(terms[::2], terms[1::2]):
            coefficients[int(entry), cell] = 1.0 if sign == "+" else -1.0
    offsets = np.zeros(16)
    offsets[::5] = 1.0
    coefficients.setflags(write=False)
    offsets.setflags(write=False)
    return coefficients, offsets


_SHEPPERD = _shepperd_map()
_FOUR = np.arange(4.0)  # the row numbers, floating so that `asarrays` moves them with the matrices


def quat_from_matrix(m: Array) -> Array:
    """Unit quaternions (w >= 0) of rotation matrices, by the largest-diagonal (Shepperd) method."""
    xp = namespace(m)
    (m,) = xp.asarrays(m)
    _check_matrix(m)
    coefficients, offsets, four = xp.asarrays(m, *_SHEPPERD, _FOUR)[1:]
    if xp.name == "numpy":
        coefficients, offsets = coefficients.astype(m.dtype, copy=False), offsets.astype(m.dtype, copy=False)
    lead = tuple(m.shape[:-2])
    # Row r of this 4x4 is 4 q_r q, with 4 q_r^2 on the diagonal: the row with the largest one divides safely.
    rows = m.reshape(lead + (9,)) @ coefficients + offsets
    diag = rows[..., ::5]
    # the best row picked by a mask and a sum (a few array operations, where a gather along an axis costs more than
    # the rest of this function on the few matrices of one frame)
    pick = xp.argmax(diag, -1)[..., None] == four
    row = xp.sum(xp.where(pick[..., :, None], rows.reshape(lead + (4, 4)), 0.0), axis=-2)
    q = row / (2.0 * xp.sqrt(xp.clip(xp.sum(xp.where(pick, diag, 0.0), axis=-1, keepdims=True), 1e-12)))
    q = xp.where(q[..., :1] < 0, -q, q)
    return _safe_normalize(xp, q)


def _rotation_map() -> np.ndarray:
    """The 9 entries of q's rotation matrix times |q|^2 / 2, less the identity's share, as a linear map of the outer
    product q q^T flattened (16,); a 10th column is |q|^2 (the trace of q q^T)."""
    # m = I + (2 / |q|^2) * (terms below), each a signed sum of products q_a q_b (w, x, y, z = 0, 1, 2, 3)
    entries = [
        "-22-33",
        "+12-03",
        "+13+02",
        "+12+03",
        "-11-33",
        "+23-01",
        "+13-02",
        "+23+01",
        "-11-22",
        "+00+11+22+33",
    ]
    table = np.zeros((16, 10))
    for column, terms in enumerate(entries):
        for sign, a, b in zip(terms[::3], terms[1::3], terms[2::3]):
            table[4 * int(a) + int(b), column] = 1.0 if sign == "+" else -1.0
    table.setflags(write=False)
    return table


_ROTATION_MAP = _rotation_map()
_EYE_FLAT = np.eye(3).reshape(9)
_EYE_FLAT.setflags(write=False)


def quat_to_matrix(q: Array) -> Array:
    """Rotation matrices (..., 3, 3) of quaternions (normalised on the way): one product of the outer product q q^T
    with a constant map, so a few array operations whatever the batch."""
    xp = namespace(q)
    (q,) = xp.asarrays(q)
    _check_last(q, 4, "quaternions")
    table, eye = xp.asarrays(q, _ROTATION_MAP, _EYE_FLAT)[1:]
    if xp.name == "numpy":
        table, eye = table.astype(q.dtype, copy=False), eye.astype(q.dtype, copy=False)
    lead = tuple(q.shape[:-1])
    terms = (q[..., :, None] * q[..., None, :]).reshape(lead + (16,)) @ table
    m = eye + (2.0 / terms[..., 9:]) * terms[..., :9]
    return m.reshape(lead + (3, 3))


def quat_from_axis_angle(axis: Array, angle: Array | float) -> Array:
    """Quaternions rotating by `angle` radians (...) about `axis` (..., 3, normalised here)."""
    xp = namespace(axis, angle)
    axis, angle = xp.asarrays(axis, angle)
    _check_last(axis, 3, "axes")
    half = angle / 2.0
    return _from_parts(xp, xp.cos(half), _safe_normalize(xp, axis) * xp.sin(half)[..., None])


def quat_log(q: Array) -> Array:
    """Scaled angle-axis (..., 3) of quaternions, angle in [0, pi] (shortest arc)."""
    xp = namespace(q)
    (q,) = xp.asarrays(q)
    _check_last(q, 4, "quaternions")
    q = xp.where(q[..., :1] < 0, -q, q)
    w, v = q[..., 0], q[..., 1:]
    n2 = _dot(xp, v, v)
    small = n2 < _SMALL_ANGLE_SQ
    n = xp.sqrt(xp.where(small, 1.0, n2))
    w_small = xp.where(small, w, 1.0)
    # 2 atan(n / w) / n = (2 / w) (1 - n^2 / (3 w^2) + ...)
    taylor = 2.0 / w_small * (1.0 - n2 / (3.0 * w_small * w_small))
    scale = xp.where(small, taylor, 2.0 * xp.atan2(n, w) / n)
    return v * scale[..., None]


def quat_exp(v: Array) -> Array:
    """Unit quaternions (..., 4) of scaled angle-axis vectors (..., 3)."""
    xp = namespace(v)
    (v,) = xp.asarrays(v)
    _check_last(v, 3, "angle-axis vectors")
    th2 = _dot(xp, v, v)
    small = th2 < _SMALL_ANGLE_SQ
    th = xp.sqrt(xp.where(small, 1.0, th2))
    w = xp.where(small, 1.0 - th2 / 8.0 + th2 * th2 / 384.0, xp.cos(th / 2.0))
    s = xp.where(small, 0.5 - th2 / 48.0 + th2 * th2 / 3840.0, xp.sin(th / 2.0) / th)
    return _from_parts(xp, w, v * s[..., None])


def _perpendicular(xp: type, u: Array) -> Array:
    """A unit vector perpendicular to u (..., 3), from its two largest-magnitude components."""
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    zero = xp.zeros_like(ux)
    first = xp.stack([-uy, ux, zero], -1)
    second = xp.stack([zero, -uz, uy], -1)
    return _safe_normalize(xp, xp.where((xp.abs(ux) > xp.abs(uz))[..., None], first, second), 1e-30)


def quat_between(u: Array, v: Array) -> Array:
    """Minimal rotation taking direction u to direction v (..., 3); antiparallel gives 180 degrees."""
    xp = namespace(u, v)
    u, v = xp.asarrays(u, v)
    _check_last(u, 3, "vectors")
    _check_last(v, 3, "vectors")
    nn2 = _dot(xp, u, u) * _dot(xp, v, v)
    nn = xp.sqrt(xp.where(nn2 > 0, nn2, 1.0))
    raw = _from_parts(xp, nn + _dot(xp, u, v), xp.cross(u, v))
    r2 = _dot(xp, raw, raw)
    # |raw|^2 = 2 |u||v| (|u||v| + u.v) ~ (|u||v| delta)^2 at angle pi - delta: below sqrt(eps) the
    # cross product's direction is noise, and any 180-degree turn about a perpendicular is as good.
    flipped = (r2 <= xp.eps(r2) * nn2)[..., None]
    half_turn = _from_parts(xp, xp.zeros_like(r2), _perpendicular(xp, u))
    return xp.where(flipped, half_turn, raw / xp.sqrt(xp.where(flipped, 1.0, r2[..., None])))


def quat_unroll(q: Array, axis: int = 0) -> Array:
    """Flip signs so consecutive quaternions along `axis` have non-negative dot (before interpolating)."""
    xp = namespace(q)
    (q,) = xp.asarrays(q)
    _check_last(q, 4, "quaternions")
    if not -q.ndim <= axis < q.ndim or axis % q.ndim == q.ndim - 1:
        raise ValueError(f"axis {axis} is not a leading axis of quaternions shaped {tuple(q.shape)}")
    s = xp.moveaxis(q, axis % q.ndim, 0)
    odd = xp.cumsum((_dot(xp, s[1:], s[:-1]) < 0) * 1, 0) % 2 == 1
    unrolled = xp.concat([s[:1], xp.where(odd[..., None], -s[1:], s[1:])], 0)
    return xp.moveaxis(unrolled, 0, axis % q.ndim)


def matrix_to_sixd(m: Array) -> Array:
    """6-D representation (..., 6): the first two columns of R, concatenated."""
    xp = namespace(m)
    (m,) = xp.asarrays(m)
    _check_matrix(m)
    return xp.concat([m[..., :, 0], m[..., :, 1]], -1)


def sixd_to_matrix(x: Array) -> Array:
    """Rotation matrices from 6-D vectors by Gram-Schmidt (any non-degenerate input is accepted)."""
    xp = namespace(x)
    (x,) = xp.asarrays(x)
    _check_last(x, 6, "6-D rotations")
    c0 = _safe_normalize(xp, x[..., :3])
    b = x[..., 3:]
    c1 = _safe_normalize(xp, b - _dot(xp, c0, b, keepdims=True) * c0)
    c2 = xp.cross(c0, c1)
    return xp.stack([c0, c1, c2], -1)


def quat_to_sixd(q: Array) -> Array:
    """6-D representation (..., 6) of quaternions."""
    return matrix_to_sixd(quat_to_matrix(q))


def sixd_to_quat(x: Array) -> Array:
    """Unit quaternions (w >= 0) of 6-D vectors."""
    return quat_from_matrix(sixd_to_matrix(x))


def euler_to_quat(angles: Array, order: str) -> Array:
    """Quaternions of Euler angles (..., 3, radians) with R = R_order[0] @ R_order[1] @ R_order[2]."""
    i, j, k, s = _parse_order(order)
    xp = namespace(angles)
    (angles,) = xp.asarrays(angles)
    _check_last(angles, 3, "Euler angles")
    half = angles / 2.0
    c, sn = xp.cos(half), xp.sin(half)
    ca, cb, cc = c[..., 0], c[..., 1], c[..., 2]
    sa, sb, sc = sn[..., 0], sn[..., 1], sn[..., 2]
    parts = [None] * 4
    parts[0] = ca * cb * cc - s * sa * sb * sc
    parts[i + 1] = sa * cb * cc + s * ca * sb * sc
    parts[j + 1] = ca * sb * cc - s * sa * cb * sc
    parts[k + 1] = ca * cb * sc + s * sa * sb * cc
    return xp.stack(parts, -1)


def quat_to_euler(q: Array, order: str) -> Array:
    """Euler angles (..., 3, radians) of quaternions: middle angle in [-pi/2, pi/2], others in (-pi, pi].

    With a = first, b = middle, c = last angle and s the order's parity, (w + q_j, q_i + s q_k) and
    (w - q_j, q_i - s q_k) have angles (a + s c)/2 and (a - s c)/2 and lengths proportional to
    cos(b/2 -+ pi/4), which stays well conditioned up to gimbal lock, where c is set to 0.
    """
    i, j, k, s = _parse_order(order)
    xp = namespace(q)
    (q,) = xp.asarrays(q)
    _check_last(q, 4, "quaternions")
    w, qi, qj, qk = q[..., 0], q[..., i + 1], q[..., j + 1], s * q[..., k + 1]
    p_re, p_im, m_re, m_im = w + qj, qi + qk, w - qj, qi - qk
    p2 = p_re * p_re + p_im * p_im
    m2 = m_re * m_re + m_im * m_im
    tol = (10.0 * xp.eps(q)) ** 2 * (p2 + m2)
    p_lock, m_lock = p2 <= tol, m2 <= tol
    p = xp.where(p_lock, 0.0, xp.sqrt(xp.where(p_lock, 1.0, p2)))
    m = xp.where(m_lock, 0.0, xp.sqrt(xp.where(m_lock, 1.0, m2)))
    plus = xp.atan2(xp.where(p_lock, 0.0, p_im), xp.where(p_lock, 1.0, p_re))
    minus = xp.atan2(xp.where(m_lock, 0.0, m_im), xp.where(m_lock, 1.0, m_re))
    plus, minus = xp.where(p_lock, minus, plus), xp.where(m_lock, plus, minus)
    first = _wrap_angle(xp, plus + minus)
    middle = 2.0 * xp.atan2(p - m, p + m)
    last = _wrap_angle(xp, s * (plus - minus)) + 0.0  # + 0.0 turns -0.0 into 0.0
    return xp.stack([first, middle, last], -1)


def euler_to_matrix(angles: Array, order: str) -> Array:
    """Rotation matrices of Euler angles (..., 3, radians) with R = R_order[0] @ R_order[1] @ R_order[2]."""
    return quat_to_matrix(euler_to_quat(angles, order))


def matrix_to_euler(m: Array, order: str) -> Array:
    """Euler angles (..., 3, radians) of rotation matrices, as quat_to_euler."""
    return quat_to_euler(quat_from_matrix(m), order)


def quat_to_xyzw(q: Array) -> Array:
    """Reorder w, x, y, z quaternions to x, y, z, w (wire formats, Unity, scipy)."""
    xp = namespace(q)
    (q,) = xp.asarrays(q)
    _check_last(q, 4, "quaternions")
    return xp.concat([q[..., 1:], q[..., :1]], -1)


def quat_from_xyzw(q: Array) -> Array:
    """Reorder x, y, z, w quaternions to w, x, y, z."""
    xp = namespace(q)
    (q,) = xp.asarrays(q)
    _check_last(q, 4, "quaternions")
    return xp.concat([q[..., 3:], q[..., :3]], -1)
