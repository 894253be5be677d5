"""Lie toolkit: round trips, agreement with scipy, the adjoint identity, batch shapes, and the
hard cases on purpose (theta = 0, tiny, around every series switch, near and at pi)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from tests.conftest import ROUND_TRIP_TOL, SCIPY_TOL
from twistcap import lie

SWITCHES = [lie.SINC_SERIES_BELOW, lie.C_SERIES_BELOW, lie.K_SERIES_BELOW]
AXES = [
    np.array([1.0, 0.0, 0.0]),
    np.array([0.0, 1.0, 0.0]),
    np.array([0.0, 0.0, 1.0]),
    np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0),
    np.array([0.36, -0.48, 0.8]),
]


def adversarial_angles() -> list[float]:
    out = [0.0, 1e-12, 1e-8, 1e-5, 0.3, 1.0, 2.0, 3.0]
    for s in SWITCHES:
        out += [s * 0.99, s, s * 1.01]
    out += [np.pi - d for d in (1e-2, 1e-4, 1e-6, 1e-8)]
    return out


def adversarial_rotvecs() -> np.ndarray:
    return np.array([t * a for t in adversarial_angles() for a in AXES])


def so3_exp_reference(phi: np.ndarray) -> np.ndarray:
    """Independent reference: the matrix exponential of the skew matrix."""
    return expm(lie.hat_so3(phi))


# ----------------------------------------------------------------------------- hat / vee


def test_hat_is_cross_product_and_vee_inverts(rng):
    w = rng.normal(size=(7, 3))
    p = rng.normal(size=(7, 3))
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", lie.hat_so3(w), p), np.cross(w, p), atol=1e-15
    )
    np.testing.assert_array_equal(lie.vee_so3(lie.hat_so3(w)), w)
    xi = rng.normal(size=(5, 6))
    np.testing.assert_array_equal(lie.vee_se3(lie.hat_se3(xi)), xi)
    X = lie.hat_se3(xi)
    np.testing.assert_array_equal(X[:, :3, 3], xi[:, :3])  # (v, omega) order
    np.testing.assert_array_equal(X[:, 3], 0.0)


# ----------------------------------------------------------------------------- SO(3)


@pytest.mark.parametrize("phi", adversarial_rotvecs(), ids=lambda p: f"{np.linalg.norm(p):.3g}")
def test_so3_exp_matches_matrix_exponential_and_scipy(phi):
    R = lie.so3_exp(phi)
    np.testing.assert_allclose(R, so3_exp_reference(phi), atol=SCIPY_TOL)
    np.testing.assert_allclose(R, Rotation.from_rotvec(phi).as_matrix(), atol=SCIPY_TOL)


@pytest.mark.parametrize("phi", adversarial_rotvecs(), ids=lambda p: f"{np.linalg.norm(p):.3g}")
def test_so3_log_exp_round_trip_adversarial(phi):
    back = lie.so3_log(lie.so3_exp(phi))
    np.testing.assert_allclose(back, phi, atol=ROUND_TRIP_TOL, rtol=0)
    np.testing.assert_allclose(
        back, Rotation.from_matrix(lie.so3_exp(phi)).as_rotvec(), atol=SCIPY_TOL
    )


@pytest.mark.parametrize("axis", AXES, ids=["x", "y", "z", "yz", "oblique"])
def test_so3_log_at_exactly_pi_is_the_half_turn_up_to_sign(axis):
    R = lie.so3_exp(np.pi * axis)
    phi = lie.so3_log(R)
    assert abs(np.linalg.norm(phi) - np.pi) < 1e-12
    assert min(np.abs(phi - np.pi * axis).max(), np.abs(phi + np.pi * axis).max()) < 1e-12
    np.testing.assert_allclose(lie.so3_exp(phi), R, atol=1e-14)


def test_so3_log_at_pi_for_exact_matrices_is_canonical():
    """diag(1, -1, -1) is a half turn about x: the log is +pi x (first non-zero positive)."""
    for R, axis in [
        (np.diag([1.0, -1.0, -1.0]), [1, 0, 0]),
        (np.diag([-1.0, 1.0, -1.0]), [0, 1, 0]),
        (np.diag([-1.0, -1.0, 1.0]), [0, 0, 1]),
    ]:
        np.testing.assert_allclose(lie.so3_log(R), np.pi * np.array(axis, float), atol=1e-15)


def test_so3_log_beats_arccos_near_pi():
    """arccos((tr R - 1)/2) loses ~1e-4 at theta = pi - 1e-6; the quaternion route does not."""
    phi = (np.pi - 1e-6) * AXES[3]
    R = lie.so3_exp(phi)
    theta_arccos = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    theta = np.linalg.norm(lie.so3_log(R))
    assert abs(theta - (np.pi - 1e-6)) < 1e-14
    assert abs(theta_arccos - (np.pi - 1e-6)) > 1e-10  # the naive formula really is worse here


def test_long_rotation_vectors_wrap():
    for phi in [np.array([30.0, 5.0, -1.0]), np.array([0.0, 0.0, 4 * np.pi + 0.1])]:
        R = lie.so3_exp(phi)
        np.testing.assert_allclose(R, Rotation.from_rotvec(phi).as_matrix(), atol=1e-12)
        back = lie.so3_log(R)
        assert np.linalg.norm(back) <= np.pi + 1e-12
        np.testing.assert_allclose(lie.so3_exp(back), R, atol=1e-12)


@pytest.mark.parametrize("switch", SWITCHES)
def test_coefficients_are_continuous_across_each_series_switch(switch):
    """Each series agrees with its closed form within 1e-15 on both sides of its switch: a typo in
    a series coefficient would show up here."""
    for t in (switch * 0.99, switch * 1.01):
        th = np.array(t)
        a_closed = np.sin(t) / t
        b_closed = (1 - np.cos(t)) / t**2
        c_closed = (t - np.sin(t)) / t**3
        k_closed = (1 - (t / 2) / np.tan(t / 2)) / t**2
        # closed forms are accurate at these angles except for cancellation ~eps/t^2
        slack = 1e-15 / t**2
        assert abs(lie.coef_a(th) - a_closed) < 1e-15
        assert abs(lie.coef_b(th) - b_closed) < max(1e-15, slack)
        assert abs(lie.coef_c(th) - c_closed) < max(1e-14, 10 * slack)
        assert abs(lie.coef_k(th) - k_closed) < max(1e-14, 10 * slack)
        # theta / sin(theta / 2) has no cancellation: the closed form is exact to an ulp or two
        q_closed = t / np.sin(t / 2)
        assert abs(lie.coef_theta_over_sin_half(th, np.sin(th / 2)) - q_closed) < 1e-15


def test_series_match_high_precision_values():
    """The series branches against values computed with mpmath-free exact Taylor sums."""
    from math import factorial

    t = 1e-3 * 0.5  # inside every series
    a = sum((-1) ** n * t ** (2 * n) / factorial(2 * n + 1) for n in range(8))
    b = sum((-1) ** n * t ** (2 * n) / factorial(2 * n + 2) for n in range(8))
    c = sum((-1) ** n * t ** (2 * n) / factorial(2 * n + 3) for n in range(8))
    th = np.array(t)
    assert abs(lie.coef_a(th) - a) < 1e-17
    assert abs(lie.coef_b(th) - b) < 1e-17
    assert abs(lie.coef_c(th) - c) < 1e-17
    t = 0.04  # inside the c and k series, outside the sinc one
    c = sum((-1) ** n * t ** (2 * n) / factorial(2 * n + 3) for n in range(10))
    # k = sum |B_2n| t^(2n-2) / (2n)!
    bern = [1 / 6, 1 / 30, 1 / 42, 1 / 30, 5 / 66, 691 / 2730]
    k = sum(bern[n - 1] * t ** (2 * n - 2) / factorial(2 * n) for n in range(1, 7))
    th = np.array(t)
    assert abs(lie.coef_c(th) - c) < 1e-17
    assert abs(lie.coef_k(th) - k) < 1e-17


# ----------------------------------------------------------------------------- SE(3)


def adversarial_twists() -> np.ndarray:
    rng = np.random.default_rng(7)
    out = []
    for phi in adversarial_rotvecs():
        out.append(np.concatenate([rng.normal(size=3), phi]))
    out.append(np.array([0.0, 100.0, 5.0, 1e-6, 0.0, 0.0]))  # tiny rotation, large translation
    out.append(np.array([0.0, 100.0, 5.0, 0.0, 1e-6, 1e-6]))
    out.append(np.array([3.0, -2.0, 1.0, 0.0, 0.0, 0.0]))  # R = I
    return np.array(out)


@pytest.mark.parametrize("xi", adversarial_twists(), ids=lambda x: f"{np.linalg.norm(x[3:]):.3g}")
def test_se3_exp_matches_matrix_exponential(xi):
    g = lie.se3_exp(xi)
    np.testing.assert_allclose(
        g, expm(lie.hat_se3(xi)), atol=1e-12 * max(1.0, np.linalg.norm(xi[:3]))
    )


@pytest.mark.parametrize("xi", adversarial_twists(), ids=lambda x: f"{np.linalg.norm(x[3:]):.3g}")
def test_se3_log_exp_round_trip(xi):
    back = lie.se3_log(lie.se3_exp(xi))
    scale = max(1.0, np.linalg.norm(xi[:3]))
    np.testing.assert_allclose(back, xi, atol=ROUND_TRIP_TOL * scale, rtol=0)


def test_se3_log_of_pure_translation_is_eq9():
    g = lie.se3_from_rt(np.eye(3), [1.0, -2.0, 3.0])
    np.testing.assert_array_equal(lie.se3_log(g), [1.0, -2.0, 3.0, 0, 0, 0])


def test_se3_log_at_pi_round_trips_through_exp():
    rng = np.random.default_rng(3)
    for axis in AXES:
        xi = np.concatenate([rng.normal(size=3), np.pi * axis])
        g = lie.se3_exp(xi)
        np.testing.assert_allclose(lie.se3_exp(lie.se3_log(g)), g, atol=1e-12)


def random_se3(rng, n):
    R = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    return lie.se3_from_rt(R, rng.normal(size=(n, 3)) * 2)


def test_exp_log_round_trip_random_groups(rng):
    g = random_se3(rng, 500)
    np.testing.assert_allclose(lie.se3_exp(lie.se3_log(g)), g, atol=ROUND_TRIP_TOL)
    R = g[:, :3, :3]
    np.testing.assert_allclose(lie.so3_exp(lie.so3_log(R)), R, atol=ROUND_TRIP_TOL)
    np.testing.assert_allclose(lie.so3_log(R), Rotation.from_matrix(R).as_rotvec(), atol=SCIPY_TOL)


def test_adjoint_conjugation_identity(rng):
    """g exp(xi) g^-1 = exp(Ad_g xi), and Ad_g xi = vee(g hat(xi) g^-1)."""
    g = random_se3(rng, 50)
    xi = rng.normal(size=(50, 6))
    Ad = lie.se3_adjoint(g)
    lhs = g @ lie.se3_exp(xi) @ lie.se3_inverse(g)
    rhs = lie.se3_exp(np.einsum("nij,nj->ni", Ad, xi))
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", Ad, xi),
        lie.vee_se3(g @ lie.hat_se3(xi) @ lie.se3_inverse(g)),
        atol=1e-12,
    )


def test_inverse(rng):
    g = random_se3(rng, 10)
    np.testing.assert_allclose(
        g @ lie.se3_inverse(g), np.broadcast_to(np.eye(4), g.shape), atol=1e-14
    )


@pytest.mark.parametrize("shape", [(), (1,), (3, 1, 2)])
def test_batch_shapes(shape, rng):
    phi = rng.normal(size=(*shape, 3))
    xi = rng.normal(size=(*shape, 6))
    assert lie.so3_exp(phi).shape == (*shape, 3, 3)
    assert lie.so3_log(lie.so3_exp(phi)).shape == (*shape, 3)
    assert lie.se3_exp(xi).shape == (*shape, 4, 4)
    assert lie.se3_log(lie.se3_exp(xi)).shape == (*shape, 6)
    assert lie.se3_adjoint(lie.se3_exp(xi)).shape == (*shape, 6, 6)
    # batched results equal the element-wise ones
    flat = phi.reshape(-1, 3)
    np.testing.assert_array_equal(
        lie.so3_exp(phi).reshape(-1, 3, 3), np.stack([lie.so3_exp(p) for p in flat])
    )


def test_nan_in_gives_nan_out_never_a_number():
    assert np.all(np.isnan(lie.so3_exp([np.nan, 0.0, 0.0])))
    assert np.all(np.isnan(lie.so3_log(np.full((3, 3), np.nan))))
    g = np.eye(4)
    g[0, 3] = np.nan
    assert np.isnan(lie.se3_log(g)[0])


def test_shape_errors_are_clear():
    with pytest.raises(ValueError, match=r"phi must have shape \(\.\.\., 3\)"):
        lie.so3_exp(np.zeros(4))
    with pytest.raises(ValueError, match=r"g must have shape \(\.\.\., 4, 4\)"):
        lie.se3_log(np.eye(3))


# ----------------------------------------------------------------------------- hypothesis

finite = st.floats(-10, 10, allow_nan=False, width=64)


@settings(max_examples=300, deadline=None)
@given(arrays(np.float64, 3, elements=finite))
def test_property_so3_round_trip(phi):
    theta = np.linalg.norm(phi)
    R = lie.so3_exp(phi)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    back = lie.so3_log(R)
    np.testing.assert_allclose(lie.so3_exp(back), R, atol=1e-13)
    if theta < np.pi - 1e-6:
        np.testing.assert_allclose(back, phi, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(
    arrays(np.float64, 3, elements=finite),
    arrays(np.float64, 3, elements=st.floats(-1, 1, width=64)),
    st.sampled_from([1.0, 1e-3, 1e-7, 1e-12, 0.0]),
)
def test_property_se3_round_trip(v, w, scale):
    """Samples near identity too (scale of omega down to 0)."""
    w = w * scale * 3.0
    xi = np.concatenate([v, w])
    g = lie.se3_exp(xi)
    if np.linalg.norm(w) < np.pi - 1e-6:
        np.testing.assert_allclose(lie.se3_log(g), xi, atol=1e-12 * max(1, np.linalg.norm(v)))
    np.testing.assert_allclose(
        lie.se3_exp(lie.se3_log(g)), g, atol=1e-12 * max(1, np.linalg.norm(v))
    )


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, 4, elements=st.floats(-1, 1, width=64)))
def test_property_quaternion_agrees_with_scipy(q):
    if np.linalg.norm(q) < 1e-3:
        return
    q = q / np.linalg.norm(q)
    R = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
    ours = lie.rotmat_to_quat(R)
    assert ours[0] >= 0
    assert min(np.abs(ours - q).max(), np.abs(ours + q).max()) < 1e-12


# ----------------------------------------------------------------------------- Plücker lines


def test_plucker_lines_and_distances(rng):
    p = rng.normal(size=(20, 3))
    d = rng.normal(size=(20, 3))
    n, m = lie.plucker_from_point_direction(p, d)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-15)
    # points on the line have zero residual
    on = p + 3.7 * d
    np.testing.assert_allclose(lie.point_line_distance(on, n, m), 0.0, atol=1e-13)
    # distance to an offset point equals the offset perpendicular to the line
    perp = np.cross(d, rng.normal(size=(20, 3)))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    off = on + 0.25 * perp
    np.testing.assert_allclose(lie.point_line_distance(off, n, m), 0.25, atol=1e-13)
    n2, m2 = lie.plucker_from_points(p, p + d)
    np.testing.assert_allclose(n2, n, atol=1e-15)
    np.testing.assert_allclose(m2, m, atol=1e-14)


def test_plucker_rejects_degenerate_lines():
    with pytest.raises(ValueError, match="direction at index \\(1,\\) is zero"):
        lie.plucker_from_point_direction(np.zeros((2, 3)), [[1.0, 0, 0], [0, 0, 0]])
    with pytest.raises(ValueError, match="zero or not finite"):
        lie.plucker_from_points([1.0, 2, 3], [1.0, 2, 3])


def test_cross_matches_numpy(rng):
    a = rng.normal(size=(4, 1, 3))
    b = rng.normal(size=(5, 3))
    np.testing.assert_array_equal(lie.cross(a, b), np.cross(a, b))


def test_quat_to_rotvec_accepts_non_unit_quaternions():
    for q in ([2.0, 2e-4, 0.0, 0.0], [3.0, 1.0, -2.0, 0.5]):
        q = np.array(q)
        np.testing.assert_allclose(
            lie.quat_to_rotvec(q), lie.quat_to_rotvec(q / np.linalg.norm(q)), atol=1e-15
        )
