"""Tests of gen2sm.geometry: every convention pinned with a known answer derived from the spec.

Expected values come from the row formulas of ``official-code.md`` §1.3 (``xyz2pose``), the
composition of §1.4, the look-at math of §4, the Fibonacci hemisphere of §3.3 and the metrics
of §7, written out independently here with numpy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gen2sm import geometry
from gen2sm.geometry import (
    GOLDEN_RATIO_CONJUGATE,
    accuracy,
    azimuth_difference,
    camera_center,
    fibonacci_viewpoints,
    look_at_rotation,
    pose_to_viewpoint,
    relative_rotation,
    rotation_error,
    rotation_to_viewpoint,
    rotation_x,
    rotation_y,
    rotation_z,
    viewpoint_to_pose,
    viewpoint_to_rotation,
    wrap_azimuth,
)

# --------------------------------------------------------------------------------------------
# independent numpy reference formulas
# --------------------------------------------------------------------------------------------


def np_xyz2pose_rotation(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Rows right / down / forward of the official xyz2pose (§1.3)."""
    t, p = math.radians(elevation_deg), math.radians(azimuth_deg)
    return np.array(
        [
            [-math.sin(p), math.cos(p), 0.0],
            [math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), -math.cos(t)],
            [-math.cos(t) * math.cos(p), -math.cos(t) * math.sin(p), -math.sin(t)],
        ]
    )


def np_rx(a_deg: float) -> np.ndarray:
    a = math.radians(a_deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def np_ry(a_deg: float) -> np.ndarray:
    a = math.radians(a_deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def np_rz(a_deg: float) -> np.ndarray:
    a = math.radians(a_deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def np_angle_deg(R: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


K_TEST = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------------------------
# viewpoint_to_rotation
# --------------------------------------------------------------------------------------------


class TestViewpointToRotation:
    def test_smoke_shape_scalar(self):
        R = viewpoint_to_rotation(10.0, 20.0)
        assert R.shape == (3, 3)

    @pytest.mark.parametrize("el, az", [(0, 0), (30, 45), (-20, 200), (75, -130), (89, 359), (-60, 10)])
    def test_rows_match_official_xyz2pose(self, el, az):
        R = viewpoint_to_rotation(float(el), float(az)).numpy()
        np.testing.assert_allclose(R, np_xyz2pose_rotation(el, az), atol=1e-12)

    def test_elevation0_azimuth0_known_matrix(self):
        # camera on +x looking at -x, right = +y, down = -z
        R = viewpoint_to_rotation(0.0, 0.0).numpy()
        expected = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
        np.testing.assert_allclose(R, expected, atol=1e-15)

    def test_world_y_maps_to_camera_x_at_el0_az0(self):
        R = viewpoint_to_rotation(0.0, 0.0).numpy()
        np.testing.assert_allclose(R @ np.array([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0], atol=1e-15)

    def test_orthonormal_det_plus_one(self):
        rng = np.random.default_rng(1)
        el = torch.from_numpy(rng.uniform(-90, 90, size=50))
        az = torch.from_numpy(rng.uniform(-360, 720, size=50))
        R = viewpoint_to_rotation(el, az)
        eye = torch.eye(3, dtype=torch.float64).expand(50, 3, 3)
        torch.testing.assert_close(R @ R.transpose(-1, -2), eye, atol=1e-12, rtol=0)
        torch.testing.assert_close(torch.linalg.det(R), torch.ones(50, dtype=torch.float64), atol=1e-12, rtol=0)

    def test_point_above_origin_appears_above_centre(self):
        # OpenCV y is down: a point on +z has negative camera y at elevation 0 (any azimuth)
        for az in (0.0, 90.0, 222.0):
            P = viewpoint_to_pose(0.0, az, 3.0).numpy()
            x = P[:3, :3] @ np.array([0.0, 0.0, 0.5]) + P[:3, 3]
            assert x[1] < 0
            assert x[1] == pytest.approx(-0.5, abs=1e-12)
            assert x[0] == pytest.approx(0.0, abs=1e-12)

    def test_increasing_azimuth_moves_camera_along_its_plus_x(self):
        for el, az in [(0.0, 0.0), (30.0, 100.0), (-40.0, 250.0)]:
            R = viewpoint_to_rotation(el, az).numpy()
            c0 = camera_center(el, az).numpy()
            c1 = camera_center(el, az + 1.0).numpy()
            d = R @ (c1 - c0)  # displacement in the camera's own frame
            assert d[0] > 0
            assert abs(d[0]) > 10 * abs(d[1])

    def test_image_up_is_projection_of_world_z(self):
        # no roll: world +z has zero camera-x component and negative camera-y component
        rng = np.random.default_rng(2)
        for el, az in zip(rng.uniform(-80, 80, 10), rng.uniform(0, 360, 10)):
            R = viewpoint_to_rotation(float(el), float(az)).numpy()
            up = R @ np.array([0.0, 0.0, 1.0])
            assert abs(up[0]) < 1e-12
            assert up[1] < 0

    def test_batch_shape_and_broadcast(self):
        el = torch.zeros(2, 1, dtype=torch.float64)
        az = torch.tensor([0.0, 90.0, 180.0], dtype=torch.float64)
        R = viewpoint_to_rotation(el, az)
        assert R.shape == (2, 3, 3, 3)
        np.testing.assert_allclose(R[1, 2].numpy(), np_xyz2pose_rotation(0.0, 180.0), atol=1e-12)

    def test_dtype_float32(self):
        R = viewpoint_to_rotation(torch.tensor([10.0]), torch.tensor([20.0]))
        assert R.dtype == torch.float32

    def test_dtype_float64(self):
        R = viewpoint_to_rotation(torch.tensor([10.0], dtype=torch.float64), torch.tensor([20.0], dtype=torch.float64))
        assert R.dtype == torch.float64

    def test_dtype_python_and_numpy(self):
        assert viewpoint_to_rotation(10, 20).dtype == torch.float64
        assert viewpoint_to_rotation(np.array([1.0, 2.0], dtype=np.float32), 3.0).dtype == torch.float64

    def test_integer_tensor_becomes_float64(self):
        R = viewpoint_to_rotation(torch.tensor(30), torch.tensor(60))
        assert R.dtype == torch.float64
        np.testing.assert_allclose(R.numpy(), np_xyz2pose_rotation(30, 60), atol=1e-12)

    def test_bad_input(self):
        with pytest.raises(ValueError, match="elevation"):
            viewpoint_to_rotation("high", 0.0)
        with pytest.raises(ValueError, match="azimuth"):
            viewpoint_to_rotation(0.0, object())

    def test_gradcheck(self):
        el = torch.tensor([10.0, -35.0], dtype=torch.float64, requires_grad=True)
        az = torch.tensor([20.0, 200.0], dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(viewpoint_to_rotation, (el, az))


# --------------------------------------------------------------------------------------------
# viewpoint_to_pose / camera_center
# --------------------------------------------------------------------------------------------


class TestViewpointToPose:
    def test_shape_and_translation(self):
        P = viewpoint_to_pose(20.0, 30.0, 2.5)
        assert P.shape == (4, 4)
        np.testing.assert_allclose(P[:3, 3].numpy(), [0.0, 0.0, 2.5])
        np.testing.assert_allclose(P[3].numpy(), [0.0, 0.0, 0.0, 1.0])
        np.testing.assert_allclose(P[:3, :3].numpy(), np_xyz2pose_rotation(20.0, 30.0), atol=1e-12)

    def test_default_radius_is_one(self):
        assert float(viewpoint_to_pose(5.0, 6.0)[2, 3]) == 1.0

    @pytest.mark.parametrize("el, az, r", [(0, 0, 1), (30, 45, 2), (-20, 200, 3.5), (80, 300, 0.7)])
    def test_camera_centre_known_answer(self, el, az, r):
        P = viewpoint_to_pose(float(el), float(az), float(r)).numpy()
        centre = -P[:3, :3].T @ P[:3, 3]
        t, p = math.radians(el), math.radians(az)
        expected = r * np.array([math.cos(t) * math.cos(p), math.cos(t) * math.sin(p), math.sin(t)])
        np.testing.assert_allclose(centre, expected, atol=1e-12)
        np.testing.assert_allclose(camera_center(float(el), float(az), float(r)).numpy(), expected, atol=1e-12)

    def test_origin_projects_to_image_centre(self):
        for el, az, r in [(0.0, 0.0, 1.0), (45.0, 123.0, 2.0), (-30.0, 300.0, 4.0)]:
            P = viewpoint_to_pose(el, az, r).numpy()
            x = P @ np.array([0.0, 0.0, 0.0, 1.0])
            np.testing.assert_allclose(x[:3], [0.0, 0.0, r], atol=1e-12)

    def test_camera_looks_at_origin(self):
        # forward axis (row 2) points from the camera centre to the origin
        el, az = 25.0, 70.0
        R = viewpoint_to_rotation(el, az).numpy()
        c = camera_center(el, az).numpy()
        np.testing.assert_allclose(R[2], -c / np.linalg.norm(c), atol=1e-12)

    def test_batch(self):
        el = torch.tensor([0.0, 30.0, 60.0], dtype=torch.float64)
        az = torch.tensor([10.0, 20.0, 30.0], dtype=torch.float64)
        r = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
        P = viewpoint_to_pose(el, az, r)
        assert P.shape == (3, 4, 4)
        np.testing.assert_allclose(P[:, 2, 3].numpy(), [1.0, 2.0, 3.0])
        C = camera_center(el, az, r)
        assert C.shape == (3, 3)
        np.testing.assert_allclose(torch.linalg.vector_norm(C, dim=-1).numpy(), [1.0, 2.0, 3.0], atol=1e-12)
        centre = -(P[:, :3, :3].transpose(-1, -2) @ P[:, :3, 3:])[..., 0]
        torch.testing.assert_close(centre, C, atol=1e-12, rtol=0)

    def test_dtypes(self):
        assert viewpoint_to_pose(1.0, 2.0, 3.0).dtype == torch.float64
        assert viewpoint_to_pose(torch.tensor(1.0), torch.tensor(2.0)).dtype == torch.float32
        assert camera_center(1, 2, 3).dtype == torch.float64
        assert camera_center(torch.tensor(1.0), torch.tensor(2.0), torch.tensor(3.0)).dtype == torch.float32
        assert camera_center(torch.tensor(1.0, dtype=torch.float64), 2.0).dtype == torch.float64

    def test_bad_radius(self):
        with pytest.raises(ValueError, match="radius"):
            viewpoint_to_pose(0.0, 0.0, "far")
        with pytest.raises(ValueError, match="radius"):
            camera_center(0.0, 0.0, "far")

    def test_gradcheck(self):
        el = torch.tensor([10.0, 50.0], dtype=torch.float64, requires_grad=True)
        az = torch.tensor([20.0, -70.0], dtype=torch.float64, requires_grad=True)
        r = torch.tensor([1.5, 2.0], dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(viewpoint_to_pose, (el, az, r))
        assert torch.autograd.gradcheck(camera_center, (el, az, r))


# --------------------------------------------------------------------------------------------
# rotation_to_viewpoint / pose_to_viewpoint
# --------------------------------------------------------------------------------------------


def _np_wrap360(a):
    return np.mod(a, 360.0)


def _np_wrap180(a):
    d = np.mod(a, 360.0)
    return np.where(d > 180.0, d - 360.0, d)


class TestRotationToViewpoint:
    def test_inverts_forward_map_random(self):
        rng = np.random.default_rng(3)
        el = rng.uniform(-89, 89, size=200)
        az = rng.uniform(-720, 720, size=200)
        R = viewpoint_to_rotation(torch.from_numpy(el), torch.from_numpy(az))
        el2, az2 = rotation_to_viewpoint(R)
        np.testing.assert_allclose(el2.numpy(), el, atol=1e-9)
        got = az2.numpy()
        assert (got >= 0).all() and (got < 360).all()
        # compare on the circle to avoid 0/360 ambiguity
        np.testing.assert_allclose(_np_wrap180(got - _np_wrap360(az)), 0.0, atol=1e-9)
        np.testing.assert_allclose(got, _np_wrap360(az), atol=1e-8)

    def test_wrap_false_range(self):
        rng = np.random.default_rng(4)
        el = rng.uniform(-89, 89, size=200)
        az = rng.uniform(0, 360, size=200)
        R = viewpoint_to_rotation(torch.from_numpy(el), torch.from_numpy(az))
        el2, az2 = rotation_to_viewpoint(R, wrap=False)
        got = az2.numpy()
        assert (got > -180).all() and (got <= 180).all()
        np.testing.assert_allclose(got, _np_wrap180(az), atol=1e-8)
        np.testing.assert_allclose(el2.numpy(), el, atol=1e-9)

    @pytest.mark.parametrize("az, wrapped, signed", [(270.0, 270.0, -90.0), (-90.0, 270.0, -90.0), (90.0, 90.0, 90.0)])
    def test_known_wraps(self, az, wrapped, signed):
        R = viewpoint_to_rotation(20.0, az)
        assert float(rotation_to_viewpoint(R)[1]) == pytest.approx(wrapped, abs=1e-9)
        assert float(rotation_to_viewpoint(R, wrap=False)[1]) == pytest.approx(signed, abs=1e-9)

    def test_exact_180_azimuth_wrap_false_in_half_open_range(self):
        # camera on -x looking at +x: an exact matrix (zeros, no rounding), azimuth must be +180, not -180
        R = torch.tensor([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]], dtype=torch.float64)
        np.testing.assert_allclose(R.numpy(), np_xyz2pose_rotation(0.0, 180.0), atol=1e-15)
        el, az = rotation_to_viewpoint(R, wrap=False)
        assert float(el) == pytest.approx(0.0, abs=1e-12)
        assert -180.0 < float(az) <= 180.0

    def test_accepts_pose_matrices(self):
        P = viewpoint_to_pose(33.0, 123.0, 2.0)
        for M in (P, P[:3]):
            el, az = rotation_to_viewpoint(M)
            assert float(el) == pytest.approx(33.0, abs=1e-9)
            assert float(az) == pytest.approx(123.0, abs=1e-9)

    def test_batch_shape(self):
        R = viewpoint_to_rotation(torch.zeros(2, 5, dtype=torch.float64), torch.zeros(2, 5, dtype=torch.float64))
        el, az = rotation_to_viewpoint(R)
        assert el.shape == (2, 5) and az.shape == (2, 5)

    def test_dtypes(self):
        R32 = viewpoint_to_rotation(torch.tensor([10.0]), torch.tensor([20.0]))
        el, az = rotation_to_viewpoint(R32)
        assert el.dtype == torch.float32 and az.dtype == torch.float32
        el, az = rotation_to_viewpoint(R32.double())
        assert el.dtype == torch.float64 and az.dtype == torch.float64
        el, az = rotation_to_viewpoint(np_xyz2pose_rotation(10.0, 20.0).tolist())
        assert el.dtype == torch.float64
        assert float(el) == pytest.approx(10.0, abs=1e-9) and float(az) == pytest.approx(20.0, abs=1e-9)

    def test_bad_shape(self):
        with pytest.raises(ValueError, match="rotation"):
            rotation_to_viewpoint(torch.zeros(3))
        with pytest.raises(ValueError, match=r"rotation.*\(2, 2\)"):
            rotation_to_viewpoint(torch.eye(2))
        with pytest.raises(ValueError, match="rotation"):
            rotation_to_viewpoint("not a matrix")

    def test_gradcheck(self):
        el = torch.tensor([10.0, -40.0], dtype=torch.float64)
        az = torch.tensor([30.0, 100.0], dtype=torch.float64)
        R = viewpoint_to_rotation(el, az).requires_grad_(True)
        assert torch.autograd.gradcheck(lambda M: rotation_to_viewpoint(M, wrap=False), (R,))


class TestPoseToViewpoint:
    def test_inverts_viewpoint_to_pose(self):
        rng = np.random.default_rng(5)
        el = rng.uniform(-89, 89, size=50)
        az = rng.uniform(0, 360, size=50)
        r = rng.uniform(0.5, 5.0, size=50)
        P = viewpoint_to_pose(torch.from_numpy(el), torch.from_numpy(az), torch.from_numpy(r))
        e2, a2, r2 = pose_to_viewpoint(P)
        np.testing.assert_allclose(e2.numpy(), el, atol=1e-9)
        np.testing.assert_allclose(_np_wrap180(a2.numpy() - az), 0.0, atol=1e-9)
        np.testing.assert_allclose(r2.numpy(), r, atol=1e-12)
        e3, a3, r3 = pose_to_viewpoint(P[:, :3], wrap=False)
        np.testing.assert_allclose(a3.numpy(), _np_wrap180(az), atol=1e-8)
        np.testing.assert_allclose(r3.numpy(), r, atol=1e-12)

    def test_radius_known_answer_general_translation(self):
        # radius is |-R^T t|, also for a translation that is not (0, 0, r)
        R = np_xyz2pose_rotation(10.0, 20.0)
        t = np.array([3.0, 4.0, 12.0])
        P = np.eye(4)
        P[:3, :3], P[:3, 3] = R, t
        assert float(pose_to_viewpoint(P)[2]) == pytest.approx(13.0, abs=1e-12)

    def test_dtype(self):
        P = viewpoint_to_pose(torch.tensor(10.0), torch.tensor(20.0), torch.tensor(2.0))
        assert all(x.dtype == torch.float32 for x in pose_to_viewpoint(P))
        assert all(x.dtype == torch.float64 for x in pose_to_viewpoint(P.double()))

    def test_bad_shape(self):
        with pytest.raises(ValueError, match="pose"):
            pose_to_viewpoint(torch.eye(3))
        with pytest.raises(ValueError, match="pose"):
            pose_to_viewpoint(torch.zeros(4))


# --------------------------------------------------------------------------------------------
# rotation_x / y / z
# --------------------------------------------------------------------------------------------


class TestAxisRotations:
    def test_right_handed_quarter_turns(self):
        e = np.eye(3)
        np.testing.assert_allclose(rotation_z(90.0).numpy() @ e[0], e[1], atol=1e-15)  # x -> y
        np.testing.assert_allclose(rotation_x(90.0).numpy() @ e[1], e[2], atol=1e-15)  # y -> z
        np.testing.assert_allclose(rotation_y(90.0).numpy() @ e[2], e[0], atol=1e-15)  # z -> x

    @pytest.mark.parametrize("a", [-170.0, -30.0, 0.0, 17.0, 90.0, 250.0])
    def test_match_numpy(self, a):
        np.testing.assert_allclose(rotation_x(a).numpy(), np_rx(a), atol=1e-15)
        np.testing.assert_allclose(rotation_y(a).numpy(), np_ry(a), atol=1e-15)
        np.testing.assert_allclose(rotation_z(a).numpy(), np_rz(a), atol=1e-15)

    def test_batch_det_dtype(self):
        a = torch.tensor([[10.0, 20.0], [30.0, 40.0]])
        for f in (rotation_x, rotation_y, rotation_z):
            R = f(a)
            assert R.shape == (2, 2, 3, 3)
            assert R.dtype == torch.float32
            torch.testing.assert_close(torch.linalg.det(R), torch.ones(2, 2))
            assert f(5).dtype == torch.float64
            assert f(a.double()).dtype == torch.float64

    def test_angle_of_rotation(self):
        assert np_angle_deg(rotation_z(30.0).numpy()) == pytest.approx(30.0, abs=1e-9)

    def test_bad_input(self):
        for f in (rotation_x, rotation_y, rotation_z):
            with pytest.raises(ValueError, match="angle"):
                f("ninety")

    def test_gradcheck(self):
        a = torch.tensor([12.0, -70.0], dtype=torch.float64, requires_grad=True)
        for f in (rotation_x, rotation_y, rotation_z):
            assert torch.autograd.gradcheck(f, (a,))


# --------------------------------------------------------------------------------------------
# fibonacci_viewpoints
# --------------------------------------------------------------------------------------------


def np_fibonacci(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Upper half of a 2n-point Fibonacci sphere (§3.3), written independently."""
    phi_g = (math.sqrt(5.0) - 1.0) / 2.0
    k = np.arange(n, 2 * n, dtype=np.float64)
    el = np.degrees(np.arcsin(k / n - 1.0))
    az = 360.0 * np.mod(k * phi_g, 1.0)
    return el, az


class TestFibonacciViewpoints:
    def test_shape_dtype(self):
        el, az = fibonacci_viewpoints(64)
        assert el.shape == (64,) and az.shape == (64,)
        assert el.dtype == torch.float64 and az.dtype == torch.float64

    def test_known_views_n64(self):
        el, az = fibonacci_viewpoints(64)
        assert float(el[0]) == pytest.approx(0.0, abs=1e-12)
        assert float(az[0]) == pytest.approx(199.5, abs=0.05)
        assert float(el[1]) == pytest.approx(0.90, abs=0.05)
        assert float(az[1]) == pytest.approx(62.0, abs=0.05)
        assert float(el[-1]) == pytest.approx(math.degrees(math.asin(1 - 1 / 64)), abs=1e-9)
        assert float(el[-1]) == pytest.approx(79.86, abs=0.005)

    def test_last_elevation_n96(self):
        el, _ = fibonacci_viewpoints(96)
        assert float(el[-1]) == pytest.approx(81.72, abs=0.005)

    @pytest.mark.parametrize("n", [1, 2, 7, 64, 88, 96, 128])
    def test_matches_numpy_formula(self, n):
        el, az = fibonacci_viewpoints(n)
        el_np, az_np = np_fibonacci(n)
        np.testing.assert_allclose(el.numpy(), el_np, atol=1e-9)
        # compare azimuths on the circle
        np.testing.assert_allclose(_np_wrap180(az.numpy() - az_np), 0.0, atol=1e-7)

    @pytest.mark.parametrize("n", [1, 5, 64, 96])
    def test_ranges(self, n):
        el, az = fibonacci_viewpoints(n)
        assert (el >= 0).all() and (el < 90).all()
        assert (az >= 0).all() and (az < 360).all()
        assert (torch.diff(el) > 0).all()

    def test_golden_ratio_constant(self):
        assert GOLDEN_RATIO_CONJUGATE == pytest.approx(0.6180339887498949, abs=1e-15)
        assert GOLDEN_RATIO_CONJUGATE**2 + GOLDEN_RATIO_CONJUGATE == pytest.approx(1.0, abs=1e-15)

    @pytest.mark.parametrize("bad", [0, -3, 2.5, True, "64", None])
    def test_bad_n(self, bad):
        with pytest.raises(ValueError, match="positive integer"):
            fibonacci_viewpoints(bad)

    def test_numpy_integer_ok(self):
        el, _ = fibonacci_viewpoints(np.int64(10))
        assert el.shape == (10,)


# --------------------------------------------------------------------------------------------
# look_at_rotation
# --------------------------------------------------------------------------------------------


def np_official_look_at(bbox, K) -> np.ndarray:
    f = 0.5 * (K[0, 0] + K[1, 1])
    u = (0.5 * (bbox[0] + bbox[2]) - K[0, 2]) / f
    v = (0.5 * (bbox[1] + bbox[3]) - K[1, 2]) / f
    return np_rx(math.degrees(math.atan(v))) @ np_ry(-math.degrees(math.atan(u)))


def _ray(bbox, K) -> np.ndarray:
    c = np.array([0.5 * (bbox[0] + bbox[2]), 0.5 * (bbox[1] + bbox[3]), 1.0])
    return np.linalg.solve(K, c)


class TestLookAtRotation:
    def test_shape_dtype_orthonormal(self):
        R = look_at_rotation([10, 20, 110, 200], K_TEST)
        assert R.shape == (3, 3) and R.dtype == torch.float64
        Rn = R.numpy()
        np.testing.assert_allclose(Rn @ Rn.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(Rn) == pytest.approx(1.0, abs=1e-12)

    @pytest.mark.parametrize("bbox", [[10, 20, 110, 200], [500, 400, 630, 470], [300, 0, 340, 60], [0, 0, 5, 5]])
    def test_official_formula(self, bbox):
        np.testing.assert_allclose(look_at_rotation(bbox, K_TEST).numpy(), np_official_look_at(bbox, K_TEST), atol=1e-12)

    def test_official_formula_mean_focal(self):
        K = np.array([[400.0, 0.0, 100.0], [0.0, 600.0, 80.0], [0.0, 0.0, 1.0]])
        bbox = [150, 20, 250, 90]
        np.testing.assert_allclose(look_at_rotation(bbox, K).numpy(), np_official_look_at(bbox, K), atol=1e-12)

    def test_identity_when_centred(self):
        # centre ((300+340)/2, (220+260)/2) = (320, 240) = principal point
        for exact in (False, True):
            R = look_at_rotation([300, 220, 340, 260], K_TEST, exact=exact)
            np.testing.assert_allclose(R.numpy(), np.eye(3), atol=1e-15)

    def test_maps_ray_onto_axis_exact_false(self):
        bbox = [500, 400, 630, 470]  # far off-centre
        d = look_at_rotation(bbox, K_TEST).numpy() @ _ray(bbox, K_TEST)
        assert d[2] > 0
        assert abs(d[0] / d[2]) < 1e-12  # exact in x
        # second-order residual in y: small relative to the original offset but not zero
        v = _ray(bbox, K_TEST)[1]
        u = _ray(bbox, K_TEST)[0]
        assert abs(d[1] / d[2]) > 1e-6
        assert abs(d[1] / d[2]) < abs(v) * u * u

    def test_maps_ray_onto_axis_exact_true(self):
        for bbox in ([500, 400, 630, 470], [0, 0, 40, 30], [600, 10, 639, 50]):
            d = look_at_rotation(bbox, K_TEST, exact=True).numpy() @ _ray(bbox, K_TEST)
            assert d[2] > 0
            assert abs(d[0] / d[2]) < 1e-12 and abs(d[1] / d[2]) < 1e-12

    def test_exact_equals_official_when_only_one_offset(self):
        # with u = 0 or v = 0 there is no second-order term
        for bbox in ([300, 400, 340, 470], [500, 220, 630, 260]):
            np.testing.assert_allclose(
                look_at_rotation(bbox, K_TEST, exact=True).numpy(), look_at_rotation(bbox, K_TEST).numpy(), atol=1e-12
            )

    def test_accepts_tensor_and_numpy(self):
        a = look_at_rotation(np.array([10, 20, 110, 200]), torch.from_numpy(K_TEST))
        b = look_at_rotation((10.0, 20.0, 110.0, 200.0), K_TEST.tolist())
        torch.testing.assert_close(a, b)

    @pytest.mark.parametrize("bbox", [[1, 2, 3], [1, 2, 3, 4, 5], np.zeros((2, 3))])
    def test_bad_bbox_shape(self, bbox):
        with pytest.raises(ValueError, match="bbox"):
            look_at_rotation(bbox, K_TEST)

    def test_ragged_bbox_message_names_bbox(self):
        with pytest.raises(ValueError, match="bbox"):
            look_at_rotation([[1, 2], [3]], K_TEST)

    def test_nan_bbox(self):
        with pytest.raises(ValueError, match="bbox"):
            look_at_rotation([1, 2, float("nan"), 4], K_TEST)

    def test_bad_K_shape(self):
        with pytest.raises(ValueError, match=r"K must have shape \(3, 3\)"):
            look_at_rotation([1, 2, 3, 4], np.eye(4))
        with pytest.raises(ValueError, match="K"):
            look_at_rotation([1, 2, 3, 4], np.eye(3)[:2])

    def test_nan_K(self):
        K = K_TEST.copy()
        K[0, 2] = np.nan
        with pytest.raises(ValueError, match="K"):
            look_at_rotation([1, 2, 3, 4], K)

    @pytest.mark.parametrize("fx, fy", [(0.0, 0.0), (-500.0, -500.0), (0.0, -1.0)])
    def test_non_positive_focal(self, fx, fy):
        K = K_TEST.copy()
        K[0, 0], K[1, 1] = fx, fy
        with pytest.raises(ValueError, match="positive focal"):
            look_at_rotation([1, 2, 3, 4], K)

    def test_one_negative_focal(self):
        K = K_TEST.copy()
        K[0, 0] = -100.0
        with pytest.raises(ValueError, match="positive focal"):
            look_at_rotation([1, 2, 3, 4], K)


# --------------------------------------------------------------------------------------------
# relative_rotation
# --------------------------------------------------------------------------------------------


class TestRelativeRotation:
    def test_shape_dtype(self):
        R = relative_rotation(20.0, 30.0, 40.0)
        assert R.shape == (3, 3) and R.dtype == torch.float64
        f32 = relative_rotation(torch.tensor(20.0), torch.tensor(30.0), torch.tensor(40.0))
        assert f32.dtype == torch.float32
        f64 = relative_rotation(
            torch.tensor(20.0, dtype=torch.float64), torch.tensor(30.0, dtype=torch.float64), torch.tensor(40.0, dtype=torch.float64)
        )
        assert f64.dtype == torch.float64

    @pytest.mark.parametrize("er, eq, aq", [(20, 30, 40), (0, 0, 90), (-10, 60, 250), (45, 45, 0)])
    def test_identity_rects_is_Rq_RrT(self, er, eq, aq):
        Rq = np_xyz2pose_rotation(eq, aq)
        Rr = np_xyz2pose_rotation(er, 0.0)
        np.testing.assert_allclose(relative_rotation(float(er), float(eq), float(aq)).numpy(), Rq @ Rr.T, atol=1e-12)
        np.testing.assert_allclose(
            relative_rotation(float(er), float(eq), float(aq), np.eye(3), np.eye(3)).numpy(), Rq @ Rr.T, atol=1e-12
        )

    def test_identity_when_query_equals_reference(self):
        for er in (-30.0, 0.0, 25.0, 70.0):
            np.testing.assert_allclose(relative_rotation(er, er, 0.0).numpy(), np.eye(3), atol=1e-12)
            np.testing.assert_allclose(relative_rotation(er, er, 360.0).numpy(), np.eye(3), atol=1e-12)

    def test_azimuth_90_is_plus_90_about_camera_y(self):
        # From the rows: R_q(0, 90) rows (-1,0,0), (0,0,-1), (0,-1,0); R_r(0, 0) rows (0,1,0), (0,0,-1), (-1,0,0)
        # R_q R_r^T = [[0,0,1],[0,1,0],[-1,0,0]] = Ry(+90): +90 deg about the camera's +y (down) axis.
        R = relative_rotation(0.0, 0.0, 90.0).numpy()
        expected = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
        np.testing.assert_allclose(R, expected, atol=1e-12)
        np.testing.assert_allclose(R, np_ry(90.0), atol=1e-12)

    def test_azimuth_sweep_at_elevation0_is_rotation_about_y(self):
        for a in (10.0, 45.0, 200.0):
            np.testing.assert_allclose(relative_rotation(0.0, 0.0, a).numpy(), np_ry(a), atol=1e-12)

    def test_elevation_only_is_rotation_about_x(self):
        # at azimuth 0 the rows are (0,1,0), (s,0,-c), (-c,0,-s); R(eq) R(er)^T has
        # [1,1] = cos(eq-er), [1,2] = -sin(eq-er), [2,1] = +sin(eq-er): Rx(+(eq - er))
        R = relative_rotation(10.0, 40.0, 0.0).numpy()
        np.testing.assert_allclose(R, np_rx(30.0), atol=1e-12)
        assert np_angle_deg(R) == pytest.approx(30.0, abs=1e-9)

    def test_with_rects_official_composition(self):
        rng = np.random.default_rng(6)
        rect_r = np_official_look_at([500, 400, 630, 470], K_TEST)
        rect_q = random_rotation(rng)
        er, eq, aq = 15.0, 35.0, 120.0
        expected = rect_q.T @ np_xyz2pose_rotation(eq, aq) @ np_xyz2pose_rotation(er, 0.0).T @ rect_r
        got = relative_rotation(er, eq, aq, torch.from_numpy(rect_r), torch.from_numpy(rect_q)).numpy()
        np.testing.assert_allclose(got, expected, atol=1e-12)
        # only one rect given
        np.testing.assert_allclose(
            relative_rotation(er, eq, aq, reference_rect=rect_r).numpy(),
            np_xyz2pose_rotation(eq, aq) @ np_xyz2pose_rotation(er, 0.0).T @ rect_r,
            atol=1e-12,
        )
        np.testing.assert_allclose(
            relative_rotation(er, eq, aq, query_rect=rect_q).numpy(),
            rect_q.T @ np_xyz2pose_rotation(eq, aq) @ np_xyz2pose_rotation(er, 0.0).T,
            atol=1e-12,
        )

    def test_rects_undo_look_at_of_true_cameras(self):
        # if the looked-at cameras are R_w = rect @ R_orig, the relative rotation of the original cameras is recovered
        rng = np.random.default_rng(7)
        rect_r, rect_q = random_rotation(rng), random_rotation(rng)
        er, eq, aq = 20.0, -15.0, 77.0
        Rr_orig = rect_r.T @ np_xyz2pose_rotation(er, 0.0)
        Rq_orig = rect_q.T @ np_xyz2pose_rotation(eq, aq)
        got = relative_rotation(er, eq, aq, rect_r, rect_q).numpy()
        np.testing.assert_allclose(got, Rq_orig @ Rr_orig.T, atol=1e-12)

    def test_batch(self):
        er = torch.tensor([0.0, 10.0, 20.0], dtype=torch.float64)
        eq = torch.tensor([5.0, 15.0, 25.0], dtype=torch.float64)
        aq = torch.tensor([30.0, 60.0, 90.0], dtype=torch.float64)
        rects = torch.from_numpy(np.stack([np_rz(a) for a in (1.0, 2.0, 3.0)]))
        R = relative_rotation(er, eq, aq, rects, rects)
        assert R.shape == (3, 3, 3)
        for i in range(3):
            exp = rects[i].numpy().T @ np_xyz2pose_rotation(float(eq[i]), float(aq[i])) @ np_xyz2pose_rotation(float(er[i]), 0).T @ rects[i].numpy()
            np.testing.assert_allclose(R[i].numpy(), exp, atol=1e-12)

    def test_bad_rect_shape(self):
        with pytest.raises(ValueError, match="reference_rect"):
            relative_rotation(0.0, 0.0, 0.0, reference_rect=np.eye(4))
        with pytest.raises(ValueError, match="query_rect"):
            relative_rotation(0.0, 0.0, 0.0, query_rect=np.eye(2))

    def test_gradcheck(self):
        er = torch.tensor([10.0], dtype=torch.float64, requires_grad=True)
        eq = torch.tensor([30.0], dtype=torch.float64, requires_grad=True)
        aq = torch.tensor([40.0], dtype=torch.float64, requires_grad=True)
        rect = torch.from_numpy(np_official_look_at([500, 400, 630, 470], K_TEST))
        assert torch.autograd.gradcheck(lambda a, b, c: relative_rotation(a, b, c, rect, rect.T), (er, eq, aq))


# --------------------------------------------------------------------------------------------
# rotation_error / accuracy
# --------------------------------------------------------------------------------------------


class TestRotationError:
    def test_equal_is_zero(self):
        R = torch.from_numpy(np_xyz2pose_rotation(12.0, 34.0))
        assert float(rotation_error(R, R)) == pytest.approx(0.0, abs=1e-5)

    def test_known_angles(self):
        eye = np.eye(3)
        assert float(rotation_error(np_rz(30.0), eye)) == pytest.approx(30.0, abs=1e-9)
        assert float(rotation_error(eye, np_rx(-75.0))) == pytest.approx(75.0, abs=1e-9)
        assert float(rotation_error(np.diag([1.0, -1.0, -1.0]), eye)) == pytest.approx(180.0, abs=1e-9)
        assert float(rotation_error(np_ry(200.0), eye)) == pytest.approx(160.0, abs=1e-9)

    def test_uses_relative_rotation_gt_T_pred(self):
        rng = np.random.default_rng(8)
        for _ in range(5):
            Rg, Rp = random_rotation(rng), random_rotation(rng)
            got = float(rotation_error(Rp, Rg))
            assert got == pytest.approx(np_angle_deg(Rg.T @ Rp), abs=1e-7)
            # invariant to a common left or right rotation
            Q = random_rotation(rng)
            assert float(rotation_error(Q @ Rp, Q @ Rg)) == pytest.approx(got, abs=1e-6)
            assert float(rotation_error(Rp @ Q, Rg @ Q)) == pytest.approx(got, abs=1e-6)

    def test_symmetric(self):
        rng = np.random.default_rng(9)
        A, B = random_rotation(rng), random_rotation(rng)
        assert float(rotation_error(A, B)) == pytest.approx(float(rotation_error(B, A)), abs=1e-9)

    def test_batch_and_broadcast(self):
        angles = np.array([0.0, 10.0, 45.0, 170.0])
        Rp = torch.from_numpy(np.stack([np_rz(a) for a in angles]))
        err = rotation_error(Rp, torch.eye(3, dtype=torch.float64))
        assert err.shape == (4,)
        np.testing.assert_allclose(err.numpy(), angles, atol=1e-5)

    def test_dtypes(self):
        R = torch.from_numpy(np_rz(30.0))
        assert rotation_error(R.float(), torch.eye(3)).dtype == torch.float32
        assert rotation_error(R, torch.eye(3, dtype=torch.float64)).dtype == torch.float64
        assert rotation_error(np_rz(30.0).tolist(), np.eye(3)).dtype == torch.float64

    def test_bad_shape(self):
        with pytest.raises(ValueError, match="rotation_pred"):
            rotation_error(np.eye(4), np.eye(3))
        with pytest.raises(ValueError, match="rotation_gt"):
            rotation_error(np.eye(3), np.eye(2))

    def test_gradcheck(self):
        Rp = torch.from_numpy(np_rz(40.0) @ np_rx(20.0)).requires_grad_(True)
        Rg = torch.from_numpy(np_ry(10.0))
        assert torch.autograd.gradcheck(lambda a: rotation_error(a, Rg), (Rp,))


class TestAccuracy:
    def test_default_keys_and_values(self):
        acc = accuracy([1.0, 7.0, 12.0, 20.0, 40.0])
        assert set(acc) == {"acc5", "acc10", "acc15", "acc30"}
        assert acc["acc5"] == pytest.approx(1 / 5)
        assert acc["acc10"] == pytest.approx(2 / 5)
        assert acc["acc15"] == pytest.approx(3 / 5)
        assert acc["acc30"] == pytest.approx(4 / 5)

    def test_strict_inequality(self):
        acc = accuracy([15.0, 30.0, 14.999], thresholds=(15, 30))
        assert acc["acc15"] == pytest.approx(1 / 3)
        assert acc["acc30"] == pytest.approx(2 / 3)

    def test_custom_thresholds_keys(self):
        acc = accuracy(torch.tensor([[1.0, 3.0], [2.0, 2.6]]), thresholds=(2.5, 45))
        assert set(acc) == {"acc2.5", "acc45"}
        assert acc["acc2.5"] == pytest.approx(2 / 4)
        assert acc["acc45"] == 1.0
        assert all(isinstance(v, float) for v in acc.values())

    def test_empty(self):
        with pytest.raises(ValueError, match="empty"):
            accuracy([])
        with pytest.raises(ValueError, match="empty"):
            accuracy(torch.zeros(0))

    def test_nan(self):
        with pytest.raises(ValueError, match="errors"):
            accuracy([1.0, float("nan")])


# --------------------------------------------------------------------------------------------
# wrap_azimuth / azimuth_difference
# --------------------------------------------------------------------------------------------


class TestAzimuthWrap:
    def test_wrap_known(self):
        got = wrap_azimuth([-10.0, 0.0, 359.5, 360.0, 725.0, -360.0, -720.5]).numpy()
        np.testing.assert_allclose(got, [350.0, 0.0, 359.5, 0.0, 5.0, 0.0, 359.5], atol=1e-12)

    def test_wrap_tiny_negative_stays_below_360(self):
        for dt in (torch.float32, torch.float64):
            w = wrap_azimuth(torch.tensor([-1e-30, -1e-12], dtype=dt))
            assert (w >= 0).all() and (w < 360).all()

    def test_difference_known(self):
        assert float(azimuth_difference(10.0, 350.0)) == pytest.approx(20.0)
        assert float(azimuth_difference(350.0, 10.0)) == pytest.approx(-20.0)
        assert float(azimuth_difference(190.0, 10.0)) == pytest.approx(180.0)
        assert float(azimuth_difference(10.0, 190.0)) == pytest.approx(180.0)  # (-180, 180]: +180 not -180
        assert float(azimuth_difference(0.0, 0.0)) == 0.0
        assert float(azimuth_difference(720.0, -1.0)) == pytest.approx(1.0)

    def test_difference_range_random(self):
        rng = np.random.default_rng(10)
        a, b = rng.uniform(-1000, 1000, 500), rng.uniform(-1000, 1000, 500)
        d = azimuth_difference(a, b).numpy()
        assert (d > -180).all() and (d <= 180).all()
        np.testing.assert_allclose(d, _np_wrap180(a - b), atol=1e-9)
        # a - d is b modulo 360
        np.testing.assert_allclose(_np_wrap180(a - d - b), 0.0, atol=1e-9)

    def test_dtypes(self):
        assert wrap_azimuth(5).dtype == torch.float64
        assert wrap_azimuth(torch.tensor([5.0])).dtype == torch.float32
        assert wrap_azimuth(torch.tensor([5.0], dtype=torch.float64)).dtype == torch.float64
        assert azimuth_difference(1, 2).dtype == torch.float64
        assert azimuth_difference(torch.tensor([1.0]), torch.tensor([2.0])).dtype == torch.float32

    def test_broadcast(self):
        d = azimuth_difference(torch.tensor([[0.0], [90.0]], dtype=torch.float64), torch.tensor([0.0, 270.0], dtype=torch.float64))
        assert d.shape == (2, 2)
        np.testing.assert_allclose(d.numpy(), [[0.0, 90.0], [90.0, 180.0]])

    def test_bad_input(self):
        with pytest.raises(ValueError, match="azimuth"):
            wrap_azimuth("north")
        with pytest.raises(ValueError, match="b"):
            azimuth_difference(1.0, "x")

    def test_gradient(self):
        a = torch.tensor([10.0, 400.0], dtype=torch.float64, requires_grad=True)
        b = torch.tensor([350.0, 20.0], dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(azimuth_difference, (a, b))
        assert torch.autograd.gradcheck(wrap_azimuth, (a,))


def test_all_exports_exist():
    for name in geometry.__all__:
        assert hasattr(geometry, name), name
