"""The studio's clothed surface: the springs against the damped oscillator's solution, the normals
against a sphere's, and the clothing outside the model's silhouette."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from twistcap import lie
from twistcap.body import load_default_human
from twistcap.body.pose import Pose
from twistcap.camera import studio_ring
from twistcap.render.raster import rasterize
from twistcap.synth.surface import (
    TISSUE_DAMPING,
    TISSUE_HZ,
    ClothedSurface,
    _spring_step,
    vertex_normals,
)

W = 2 * np.pi * TISSUE_HZ


@pytest.fixture(scope="module")
def full():
    return load_default_human("full")


def test_one_spring_step_is_the_oscillator_s_solution():
    """From an offset and a velocity, under a constant push, over one frame: scipy's
    integration of x'' + 2 z w x' + w^2 x = f."""
    x0, v0, f, dt = 0.004, -0.3, 7.0, 1 / 60

    def rhs(_t, y):
        return [y[1], f - 2 * TISSUE_DAMPING * W * y[1] - W**2 * y[0]]

    want = solve_ivp(rhs, (0, dt), [x0, v0], rtol=1e-12, atol=1e-14).y[:, -1]
    Phi, Gamma = _spring_step(dt)
    np.testing.assert_allclose(Phi @ [x0, v0] + Gamma * f, want, rtol=1e-8, atol=1e-12)


def test_a_steady_acceleration_deflects_the_flesh_by_a_over_w_squared(full):
    """The whole body accelerating along x at 4 m/s^2 from frame 30: once the ringing has
    died down, every segment's flesh lags by a / w^2 (3.5 mm at 4 m/s^2), against the push."""
    fps, a = 60.0, 4.0
    t = np.arange(180) / fps
    x = 0.5 * a * np.clip(t - 0.5, 0.0, None) ** 2
    poses = [Pose(lie.se3_from_rt(np.eye(3), [xi, 0.0, 0.0]), *_rest_joints(full)) for xi in x]
    springs = ClothedSurface(full, poses, fps).springs
    np.testing.assert_allclose(springs[:29], 0.0, atol=1e-15)  # no push yet
    settled = springs[-30:-1]  # the last frame has no second difference
    np.testing.assert_allclose(settled[..., 0], -a / W**2, rtol=1e-6)
    np.testing.assert_allclose(settled[..., 1:], 0.0, atol=1e-15)


def _rest_joints(model):
    rest = Pose.identity(model.skeleton)
    return rest.rotations, rest.angles


def _uv_sphere(n_lat=40, n_lon=80):
    lat = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    ring = np.stack([np.outer(np.sin(lat), np.cos(lon)), np.outer(np.sin(lat), np.sin(lon)),
                     np.repeat(np.cos(lat)[:, None], n_lon, axis=1)], axis=-1).reshape(-1, 3)  # fmt: skip
    V = np.vstack([[0, 0, 1.0], ring, [0, 0, -1.0]])
    idx = lambda i, j: 1 + i * n_lon + j % n_lon  # noqa: E731
    faces = [(0, idx(0, j), idx(0, j + 1)) for j in range(n_lon)]
    for i in range(n_lat - 2):
        for j in range(n_lon):
            faces += [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)),
                      (idx(i, j), idx(i + 1, j + 1), idx(i, j + 1))]  # fmt: skip
    faces += [(len(V) - 1, idx(n_lat - 2, j + 1), idx(n_lat - 2, j)) for j in range(n_lon)]
    return V, np.array(faces)


def test_vertex_normals_of_a_sphere_point_outwards_along_the_radius():
    """Within a degree of the radius, less on a finer sphere (the area weighting leans
    towards the larger of the skewed triangles next to the poles)."""
    worst = []
    for n_lat in (40, 80):
        V, F = _uv_sphere(n_lat, 2 * n_lat)
        tri = V[F]
        outward = np.einsum("fa,fa->f", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                            tri.mean(axis=1))  # fmt: skip
        assert np.all(outward > 0)  # the fixture's faces are counter-clockwise from outside
        n = vertex_normals(V, F)
        worst.append(np.degrees(np.arccos(np.clip(np.einsum("va,va->v", n, V), -1, 1))).max())
    assert worst[0] < 1.0 and worst[1] < 0.6 * worst[0], worst


def test_the_clothing_lies_outside_the_model_s_silhouette(full, human):
    """A still pose (no spring moves): the clothed full mesh's silhouette holds the decimated
    model's in every camera, but for the two meshes' own differences along the outline, and is
    larger by about the clothing's thickness times the outline's length."""
    pose = Pose.identity(human.skeleton)
    surface = ClothedSurface(full, [pose] * 3, 60.0)
    np.testing.assert_array_equal(surface.springs, 0.0)
    for cam in studio_ring(4):
        clothed = rasterize(cam, surface.vertices(1), surface.faces).mask
        model = rasterize(cam, human.vertices(pose), human.mesh.faces).mask
        assert (model & ~clothed).sum() < 0.01 * model.sum()
        gained = (clothed & ~model).sum() / model.sum()
        assert 0.03 < gained < 0.3, gained
