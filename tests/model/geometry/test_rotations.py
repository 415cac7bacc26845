"""Rotation math vs scipy's Rotation, numpy vs torch agreement, round trips, broadcasting, gradients."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation, Slerp

from gesturecast.model.core.arrays import namespace
from gesturecast.model.core.errors import GesturecastError
from gesturecast.model.geometry import rotations as rot

ORDERS = rot.EULER_ORDERS
TOL = dict(atol=1e-12, rtol=0)


def random_quats(rng: np.random.Generator, *shape: int) -> np.ndarray:
    """Uniform random unit quaternions (w, x, y, z)."""
    q = rng.normal(size=shape + (4,))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def scipy_rot(q: np.ndarray) -> Rotation:
    """scipy Rotation of w, x, y, z quaternions (scipy stores x, y, z, w)."""
    return Rotation.from_quat(q[..., [1, 2, 3, 0]].reshape(-1, 4))


def from_scipy(r: Rotation) -> np.ndarray:
    """w, x, y, z quaternions of a scipy Rotation."""
    return r.as_quat()[..., [3, 0, 1, 2]]


def assert_same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-12) -> None:
    """Quaternions a and b describe the same rotations (q and -q are equal)."""
    dots = np.abs(np.sum(np.asarray(a) * np.asarray(b), axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=atol, rtol=0)


def half_turns() -> np.ndarray:
    """180-degree rotations about coordinate axes, diagonals and random axes (the hard case for matrix->quat)."""
    axes = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, 0, -1], [0, -1, 1], [1, 1, 1], [-1, 2, 0.5]])
    axes = np.concatenate([axes, np.random.default_rng(7).normal(size=(20, 3))])
    axes = axes / np.linalg.norm(axes, axis=-1, keepdims=True)
    return np.concatenate([np.zeros((len(axes), 1)), axes], axis=-1)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


# ---------------------------------------------------------------- against scipy


def test_mul_inv_apply_match_scipy(rng: np.random.Generator) -> None:
    a, b = random_quats(rng, 200), random_quats(rng, 200)
    v = rng.normal(size=(200, 3))
    assert_same_rotation(rot.quat_mul(a, b), from_scipy(scipy_rot(a) * scipy_rot(b)))
    assert_same_rotation(rot.quat_inv(a), from_scipy(scipy_rot(a).inv()))
    np.testing.assert_allclose(rot.quat_apply(a, v), scipy_rot(a).apply(v), **TOL)
    np.testing.assert_allclose(rot.quat_mul(a, rot.quat_inv(a)), rot.quat_identity((200,)), **TOL)
    np.testing.assert_allclose(rot.quat_inv(2.0 * a), rot.quat_inv(a) / 2.0, **TOL)


def test_matrix_conversions_match_scipy(rng: np.random.Generator) -> None:
    q = random_quats(rng, 300)
    m = scipy_rot(q).as_matrix()
    np.testing.assert_allclose(rot.quat_to_matrix(q), m, **TOL)
    back = rot.quat_from_matrix(m)
    assert np.all(back[..., 0] >= 0)
    assert_same_rotation(back, q)
    np.testing.assert_allclose(back, Rotation.from_matrix(m).as_quat(canonical=True)[:, [3, 0, 1, 2]], **TOL)


def test_matrix_to_quat_half_turns_have_no_nan() -> None:
    q = half_turns()
    m = scipy_rot(q).as_matrix()
    back = rot.quat_from_matrix(m)
    assert np.isfinite(back).all()
    assert_same_rotation(back, q)
    np.testing.assert_allclose(rot.quat_to_matrix(back), m, **TOL)
    exact = np.array([np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1]), np.eye(3)])
    np.testing.assert_allclose(rot.quat_to_matrix(rot.quat_from_matrix(exact)), exact, **TOL)


def test_axis_angle_log_exp_match_scipy(rng: np.random.Generator) -> None:
    axis = rng.normal(size=(100, 3))
    angle = rng.uniform(-2 * math.pi, 2 * math.pi, size=100)
    unit = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    expected = from_scipy(Rotation.from_rotvec(unit * angle[:, None]))
    assert_same_rotation(rot.quat_from_axis_angle(axis, angle), expected)
    q = random_quats(rng, 300)
    v = rot.quat_log(q)
    np.testing.assert_allclose(v, scipy_rot(q).as_rotvec(), atol=1e-12, rtol=0)
    assert np.linalg.norm(v, axis=-1).max() <= math.pi + 1e-12
    assert_same_rotation(rot.quat_exp(v), q)
    np.testing.assert_allclose(rot.quat_exp(v), from_scipy(Rotation.from_rotvec(v)), atol=1e-12, rtol=0)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 1e-5, 9.9e-5, 1.01e-4, 0.3, math.pi - 1e-9, math.pi])
def test_log_exp_round_trip_small_and_large_angles(angle: float, rng: np.random.Generator) -> None:
    axis = rng.normal(size=(20, 3))
    v = axis / np.linalg.norm(axis, axis=-1, keepdims=True) * angle
    q = rot.quat_exp(v)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15, rtol=0)
    np.testing.assert_allclose(q, from_scipy(Rotation.from_rotvec(v)), atol=1e-15, rtol=0)
    back = rot.quat_log(q)
    if angle < math.pi:
        np.testing.assert_allclose(back, v, atol=1e-15, rtol=1e-12)
    np.testing.assert_allclose(rot.quat_log(-q), back, atol=1e-15, rtol=1e-12)


def test_between_is_the_minimal_rotation(rng: np.random.Generator) -> None:
    u, v = rng.normal(size=(200, 3)), 3.0 * rng.normal(size=(200, 3))
    q = rot.quat_between(u, v)
    un, vn = u / np.linalg.norm(u, axis=-1, keepdims=True), v / np.linalg.norm(v, axis=-1, keepdims=True)
    np.testing.assert_allclose(rot.quat_apply(q, un), vn, atol=1e-12, rtol=0)
    angle = np.arccos(np.clip(np.sum(un * vn, axis=-1), -1, 1))
    np.testing.assert_allclose(np.linalg.norm(rot.quat_log(q), axis=-1), angle, atol=1e-7, rtol=0)
    aligned = np.stack([from_scipy(Rotation.align_vectors(vn[i : i + 1], un[i : i + 1])[0]) for i in range(10)])
    assert_same_rotation(q[:10], aligned, atol=1e-12)


def test_between_parallel_and_antiparallel(rng: np.random.Generator) -> None:
    u = np.concatenate([np.eye(3), -np.eye(3), rng.normal(size=(20, 3))])
    assert_same_rotation(rot.quat_between(u, 2 * u), rot.quat_identity((len(u),)))
    for v in (-u, -u + 1e-12 * rng.normal(size=u.shape), -u + 1e-6 * rng.normal(size=u.shape)):
        q = rot.quat_between(u, v)
        assert np.isfinite(q).all()
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12, rtol=0)
        vn = v / np.linalg.norm(v, axis=-1, keepdims=True)
        un = u / np.linalg.norm(u, axis=-1, keepdims=True)
        np.testing.assert_allclose(rot.quat_apply(q, un), vn, atol=1e-7, rtol=0)


def test_slerp_matches_scipy_and_hits_endpoints(rng: np.random.Generator) -> None:
    a, b = random_quats(rng, 50), random_quats(rng, 50)
    assert_same_rotation(rot.quat_slerp(a, b, 0.0), a)
    assert_same_rotation(rot.quat_slerp(a, b, 1.0), b)
    t = rng.uniform(size=50)
    got = rot.quat_slerp(a, b, t)
    for i in range(5):
        spline = Slerp([0.0, 1.0], scipy_rot(np.stack([a[i], b[i]])))
        assert_same_rotation(got[i], from_scipy(spline([0.5, t[i]])[1]))
        assert_same_rotation(rot.quat_slerp(a[i], b[i], 0.5), from_scipy(spline([0.5])[0]))
    assert_same_rotation(rot.quat_slerp(a, -b, t), got)  # shortest path whatever the sign
    np.testing.assert_allclose(np.linalg.norm(got, axis=-1), 1.0, atol=1e-14, rtol=0)


def test_slerp_stable_when_nearly_equal(rng: np.random.Generator) -> None:
    a = random_quats(rng, 30)
    for eps in (0.0, 1e-12, 1e-7, 1e-4):
        b = rot.quat_normalize(a + eps * rng.normal(size=a.shape))
        got = rot.quat_slerp(a, b, 0.25)
        assert np.isfinite(got).all()
        np.testing.assert_allclose(np.linalg.norm(got, axis=-1), 1.0, atol=1e-14, rtol=0)
        expected = rot.quat_mul(a, rot.quat_exp(0.25 * rot.quat_log(rot.quat_mul(rot.quat_inv(a), b))))
        assert_same_rotation(got, expected, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_matches_scipy_all_orders(order: str, rng: np.random.Generator) -> None:
    angles = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(300, 3))
    expected = Rotation.from_euler(order, angles)
    q = rot.euler_to_quat(angles, order)
    assert_same_rotation(q, from_scipy(expected))
    np.testing.assert_allclose(rot.euler_to_matrix(angles, order), expected.as_matrix(), **TOL)
    np.testing.assert_allclose(rot.quat_to_euler(q, order), angles, atol=1e-12, rtol=0)
    np.testing.assert_allclose(rot.matrix_to_euler(expected.as_matrix(), order), angles, atol=1e-12, rtol=0)
    qr = random_quats(rng, 300)
    np.testing.assert_allclose(rot.quat_to_euler(qr, order), scipy_rot(qr).as_euler(order), atol=1e-12, rtol=0)
    assert_same_rotation(rot.euler_to_quat(rot.quat_to_euler(qr, order), order), qr)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_near_gimbal_lock(order: str, rng: np.random.Generator) -> None:
    n = 40
    middle = np.repeat([math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-9, -math.pi / 2 + 1e-12], n // 4)
    angles = np.stack([rng.uniform(-3, 3, n), middle, rng.uniform(-3, 3, n)], axis=-1)
    q = rot.euler_to_quat(angles, order)
    got = rot.quat_to_euler(q, order)
    assert np.isfinite(got).all()
    assert_same_rotation(rot.euler_to_quat(got, order), q, atol=1e-14)
    np.testing.assert_allclose(rot.euler_to_matrix(got, order), rot.quat_to_matrix(q), atol=1e-12, rtol=0)
    np.testing.assert_allclose(got[: n // 2, 2], 0.0, atol=0)  # exact lock: last angle is zero
    np.testing.assert_allclose(np.abs(got[:, 1]), math.pi / 2, atol=1e-8, rtol=0)


def test_sixd_round_trips_and_gram_schmidt(rng: np.random.Generator) -> None:
    q = random_quats(rng, 200)
    m = rot.quat_to_matrix(q)
    x = rot.matrix_to_sixd(m)
    np.testing.assert_allclose(x, np.concatenate([m[:, :, 0], m[:, :, 1]], axis=-1), **TOL)
    np.testing.assert_allclose(rot.quat_to_sixd(q), x, **TOL)
    np.testing.assert_allclose(rot.sixd_to_matrix(x), m, **TOL)
    assert_same_rotation(rot.sixd_to_quat(x), q)
    raw = rng.normal(size=(200, 6))
    r = rot.sixd_to_matrix(raw)
    np.testing.assert_allclose(np.swapaxes(r, -1, -2) @ r, np.broadcast_to(np.eye(3), r.shape), atol=1e-12, rtol=0)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12, rtol=0)
    np.testing.assert_allclose(r[:, :, 0], raw[:, :3] / np.linalg.norm(raw[:, :3], axis=-1, keepdims=True), **TOL)
    c0, b = r[:, :, 0], raw[:, 3:]
    c1 = b - np.sum(c0 * b, axis=-1, keepdims=True) * c0
    np.testing.assert_allclose(r[:, :, 1], c1 / np.linalg.norm(c1, axis=-1, keepdims=True), **TOL)
    np.testing.assert_allclose(r[:, :, 2], np.cross(r[:, :, 0], r[:, :, 1]), **TOL)


def test_unroll_makes_consecutive_dots_positive(rng: np.random.Generator) -> None:
    smooth = rot.quat_exp(np.cumsum(0.2 * rng.normal(size=(60, 3, 3)), axis=0))
    signs = rng.choice([-1.0, 1.0], size=(60, 3, 1))
    flipped = smooth * signs
    out = rot.quat_unroll(flipped)
    assert np.all(np.sum(out[1:] * out[:-1], axis=-1) >= 0)
    np.testing.assert_allclose(np.abs(out), np.abs(flipped), atol=0)
    np.testing.assert_allclose(out, smooth * np.sign(np.sum(out[:1] * smooth[:1], axis=-1, keepdims=True)), **TOL)
    out_t = rot.quat_unroll(np.swapaxes(flipped, 0, 1), axis=1)
    np.testing.assert_allclose(out_t, np.swapaxes(out, 0, 1), atol=0)
    np.testing.assert_allclose(rot.quat_unroll(flipped, axis=-3), out, atol=0)
    with pytest.raises(ValueError):
        rot.quat_unroll(flipped, axis=2)


def test_xyzw_helpers_and_identity(rng: np.random.Generator) -> None:
    q = random_quats(rng, 7)
    np.testing.assert_array_equal(rot.quat_to_xyzw(q), q[:, [1, 2, 3, 0]])
    np.testing.assert_allclose(rot.quat_to_xyzw(q), scipy_rot(q).as_quat(canonical=False), **TOL)
    np.testing.assert_array_equal(rot.quat_from_xyzw(rot.quat_to_xyzw(q)), q)
    ident = rot.quat_identity((2, 3))
    assert ident.shape == (2, 3, 4) and isinstance(ident, np.ndarray)
    np.testing.assert_array_equal(ident[..., 0], 1.0)
    like = torch.zeros(1, dtype=torch.float32)
    ident_t = rot.quat_identity((5,), like)
    assert isinstance(ident_t, torch.Tensor) and ident_t.dtype == torch.float32 and ident_t.shape == (5, 4)


def test_bad_order_and_shapes_raise() -> None:
    with pytest.raises(GesturecastError, match="rotation order"):
        rot.euler_to_quat(np.zeros(3), "XYX")
    with pytest.raises(GesturecastError, match="rotation order"):
        rot.quat_to_euler(rot.quat_identity(()), "zyx")
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\)"):
        rot.quat_mul(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="3, 3"):
        rot.quat_from_matrix(np.zeros((4, 4)))


# ---------------------------------------------------------------- numpy and torch alike


def _cases(rng: np.random.Generator) -> list[tuple[str, object, tuple]]:
    """(name, function, numpy float64 inputs) for every public function."""
    q, q2 = random_quats(rng, 6, 5), random_quats(rng, 6, 5)
    v, u = rng.normal(size=(6, 5, 3)), rng.normal(size=(6, 5, 3))
    angles = rng.uniform(-3, 3, size=(6, 5, 3))
    m, sixd = rot.quat_to_matrix(q), rng.normal(size=(6, 5, 6))
    cases = [
        ("mul", rot.quat_mul, (q, q2)),
        ("inv", rot.quat_inv, (q,)),
        ("normalize", rot.quat_normalize, (3 * q,)),
        ("apply", rot.quat_apply, (q, v)),
        ("slerp", rot.quat_slerp, (q, q2, rng.uniform(size=(6, 5)))),
        ("from_matrix", rot.quat_from_matrix, (m,)),
        ("to_matrix", rot.quat_to_matrix, (q,)),
        ("axis_angle", rot.quat_from_axis_angle, (v, angles[..., 0])),
        ("log", rot.quat_log, (q,)),
        ("exp", rot.quat_exp, (v,)),
        ("between", rot.quat_between, (u, v)),
        ("unroll", rot.quat_unroll, (q,)),
        ("to_sixd", rot.quat_to_sixd, (q,)),
        ("sixd_to_quat", rot.sixd_to_quat, (sixd,)),
        ("matrix_to_sixd", rot.matrix_to_sixd, (m,)),
        ("sixd_to_matrix", rot.sixd_to_matrix, (sixd,)),
        ("to_xyzw", rot.quat_to_xyzw, (q,)),
        ("from_xyzw", rot.quat_from_xyzw, (q,)),
    ]
    for order in ORDERS:
        cases += [
            (f"euler_to_quat_{order}", lambda a, o=order: rot.euler_to_quat(a, o), (angles,)),
            (f"quat_to_euler_{order}", lambda x, o=order: rot.quat_to_euler(x, o), (q,)),
            (f"euler_to_matrix_{order}", lambda a, o=order: rot.euler_to_matrix(a, o), (angles,)),
            (f"matrix_to_euler_{order}", lambda x, o=order: rot.matrix_to_euler(x, o), (m,)),
        ]
    return cases


def test_numpy_and_torch_agree(rng: np.random.Generator) -> None:
    for name, fn, args in _cases(rng):
        out_np = fn(*args)
        out_t = fn(*(torch.from_numpy(a) for a in args))
        assert isinstance(out_np, np.ndarray), name
        assert isinstance(out_t, torch.Tensor) and out_t.dtype == torch.float64, name
        np.testing.assert_allclose(out_t.numpy(), out_np, atol=1e-6, rtol=0, err_msg=name)


def test_float32_and_mixed_inputs_keep_the_array_kind(rng: np.random.Generator) -> None:
    q = random_quats(rng, 4).astype(np.float32)
    assert rot.quat_slerp(q, q[::-1], 0.5).dtype == np.float32
    assert rot.quat_to_euler(q, "ZYX").dtype == np.float32
    assert rot.quat_from_matrix(rot.quat_to_matrix(q)).dtype == np.float32
    mixed = rot.quat_apply(torch.from_numpy(q), [1, 0, 0])
    assert isinstance(mixed, torch.Tensor) and mixed.dtype == torch.float32
    assert rot.quat_mul([1, 0, 0, 0], [0, 1, 0, 0]).tolist() == [0.0, 1.0, 0.0, 0.0]
    assert namespace(q).name == "numpy" and namespace(q, torch.zeros(1)).name == "torch"


def test_broadcasting_leading_dims(rng: np.random.Generator) -> None:
    a, b = random_quats(rng, 2, 5), random_quats(rng, 5)
    full = np.broadcast_to(b, (2, 5, 4))
    np.testing.assert_allclose(rot.quat_mul(a, b), rot.quat_mul(a, full), atol=0)
    assert rot.quat_mul(torch.from_numpy(a), torch.from_numpy(b)).shape == (2, 5, 4)
    v = rng.normal(size=(5, 3))
    np.testing.assert_allclose(rot.quat_apply(a, v), rot.quat_apply(a, np.broadcast_to(v, (2, 5, 3))), atol=0)
    assert rot.quat_apply(torch.from_numpy(a), torch.from_numpy(v)).shape == (2, 5, 3)
    assert rot.quat_slerp(a, b, np.linspace(0, 1, 5)).shape == (2, 5, 4)
    assert rot.quat_slerp(torch.from_numpy(a), torch.from_numpy(b), 0.3).shape == (2, 5, 4)
    assert rot.quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.zeros((2, 5))).shape == (2, 5, 4)
    assert rot.quat_between(rng.normal(size=(2, 1, 3)), rng.normal(size=(4, 3))).shape == (2, 4, 4)
    assert rot.quat_to_euler(a, "YXZ").shape == (2, 5, 3)
    assert rot.quat_from_matrix(rot.quat_to_matrix(a)).shape == (2, 5, 4)
    assert rot.sixd_to_matrix(np.zeros((2, 5, 6)) + [1, 0, 0, 0, 1, 0]).shape == (2, 5, 3, 3)


# ---------------------------------------------------------------- gradients


def test_gradcheck(rng: np.random.Generator) -> None:
    def t(x: np.ndarray) -> torch.Tensor:
        return torch.tensor(x, dtype=torch.float64, requires_grad=True)

    q, q2 = random_quats(rng, 3), random_quats(rng, 3)
    assert torch.autograd.gradcheck(rot.quat_log, (t(q),))
    assert torch.autograd.gradcheck(rot.quat_exp, (t(rng.normal(size=(3, 3))),))
    assert torch.autograd.gradcheck(rot.quat_exp, (t(1e-6 * rng.normal(size=(3, 3))),))
    assert torch.autograd.gradcheck(lambda a, b: rot.quat_slerp(a, b, 0.3), (t(q), t(q2)))
    assert torch.autograd.gradcheck(rot.sixd_to_matrix, (t(rng.normal(size=(3, 6))),))
    assert torch.autograd.gradcheck(rot.quat_from_matrix, (t(rot.quat_to_matrix(q)),))
    assert torch.autograd.gradcheck(lambda x: rot.quat_to_euler(x, "ZXY"), (t(q),))
    assert torch.autograd.gradcheck(rot.quat_between, (t(rng.normal(size=(3, 3))), t(rng.normal(size=(3, 3)))))


def test_backward_at_identity_and_degenerate_points_is_finite() -> None:
    def grad_of(fn, x: np.ndarray) -> np.ndarray:
        leaf = torch.tensor(x, dtype=torch.float64, requires_grad=True)
        fn(leaf).sum().backward()
        return leaf.grad.numpy()

    ident = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])  # identity and a half turn
    checks = {
        "log": grad_of(rot.quat_log, ident),
        "exp": grad_of(rot.quat_exp, np.zeros((2, 3))),
        "exp_log": grad_of(lambda x: rot.quat_exp(rot.quat_log(x)), ident),
        "slerp_equal": grad_of(lambda x: rot.quat_slerp(x, x.detach(), 0.4), ident),
        "from_matrix": grad_of(rot.quat_from_matrix, np.stack([np.eye(3), np.diag([1.0, -1, -1])])),
        "between_same": grad_of(lambda x: rot.quat_between(x, x.detach()), np.eye(3)),
        "between_opposite": grad_of(lambda x: rot.quat_between(x, -x.detach()), np.eye(3)),
        "sixd": grad_of(rot.sixd_to_quat, np.array([[1.0, 0, 0, 0, 1, 0]])),
        "normalize": grad_of(rot.quat_normalize, np.zeros((1, 4))),
    }
    for order in ORDERS:
        locks = np.zeros((3, 4))  # identity, then exactly +-90 degrees about the middle axis (exact lock)
        locks[:, 0] = [1.0, math.sqrt(0.5), math.sqrt(0.5)]
        locks[1:, 1 + "XYZ".index(order[1])] = [math.sqrt(0.5), -math.sqrt(0.5)]
        checks[f"euler_{order}"] = grad_of(lambda x, o=order: rot.quat_to_euler(x, o), locks)
    for name, grad in checks.items():
        assert np.isfinite(grad).all(), name
    assert np.abs(checks["log"][0]).sum() > 0  # a real gradient, not a masked-out zero
