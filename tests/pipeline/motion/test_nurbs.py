"""NURBS evaluation against geomdl, gradients, fitting with loop constraints, save/load."""

import numpy as np
import pytest
import torch
from geomdl import NURBS

from pipeline.errors import ShapeError
from pipeline.motion.nurbs import (bspline_basis, clamped_uniform_knots, evaluate_nurbs, fit_nurbs,
                                   sample_times, seam_rows)
from pipeline.motion.types import ActionSpec, ContactSchedule, MotionInit, NurbsMotion


def _geomdl_curve(ctrl, w, knots, s):
    c = NURBS.Curve()
    c.degree = 3
    c.ctrlptsw = [list(p * wi) + [wi] for p, wi in zip(ctrl, w)]
    c.knotvector = list(knots)
    return np.array(c.evaluate_list(list(s)))


@pytest.mark.parametrize("n_ctrl,dim", [(4, 3), (9, 3), (16, 2)])
def test_matches_geomdl(n_ctrl, dim):
    rng = np.random.default_rng(n_ctrl)
    ctrl = rng.normal(size=(n_ctrl, dim))
    w = rng.uniform(0.3, 6.0, n_ctrl)
    knots = clamped_uniform_knots(n_ctrl)
    s = np.linspace(0, 1, 37)
    ours = evaluate_nurbs(torch.tensor(ctrl), torch.tensor(w), knots, s).numpy()
    ref = _geomdl_curve(ctrl, w, knots, s)
    assert np.abs(ours - ref).max() <= 1e-5


def test_non_uniform_knots_match_geomdl():
    knots = np.array([0, 0, 0, 0, 0.1, 0.15, 0.5, 0.9, 1, 1, 1, 1.0])
    rng = np.random.default_rng(3)
    ctrl, w = rng.normal(size=(8, 3)), rng.uniform(0.5, 3, 8)
    s = np.linspace(0, 1, 50)
    ours = evaluate_nurbs(torch.tensor(ctrl), torch.tensor(w), knots, s).numpy()
    assert np.abs(ours - _geomdl_curve(ctrl, w, knots, s)).max() <= 1e-5


def test_basis_partition_of_unity_and_clamped_ends():
    knots = clamped_uniform_knots(10)
    B = bspline_basis(torch.tensor(knots), torch.tensor(sample_times(30))).numpy()
    np.testing.assert_allclose(B.sum(1), 1.0, atol=1e-12)
    assert B[0, 0] == 1.0 and B[-1, -1] == 1.0   # clamped: the curve starts/ends on c_0/c_{N-1}


def test_batched_over_joints_equals_one_by_one():
    rng = np.random.default_rng(1)
    ctrl, w = torch.tensor(rng.normal(size=(5, 12, 3))), torch.tensor(rng.uniform(1, 4, (5, 12)))
    knots, s = clamped_uniform_knots(12), torch.linspace(0, 1, 20, dtype=torch.float64)
    batched = evaluate_nurbs(ctrl, w, knots, s)
    for j in range(5):
        torch.testing.assert_close(batched[j], evaluate_nurbs(ctrl[j], w[j], knots, s))


def test_gradients_match_finite_differences():
    rng = np.random.default_rng(2)
    ctrl = torch.tensor(rng.normal(size=(2, 7, 3)), requires_grad=True)
    w = torch.tensor(rng.uniform(0.5, 3, (2, 7)), requires_grad=True)
    knots, s = clamped_uniform_knots(7), torch.linspace(0, 1, 11, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda c, ww: evaluate_nurbs(c, ww, knots, s), (ctrl, w))


def test_shape_errors():
    with pytest.raises(ShapeError):
        evaluate_nurbs(torch.zeros(6, 3), torch.ones(6), clamped_uniform_knots(7), torch.zeros(4))
    with pytest.raises(ShapeError):
        evaluate_nurbs(torch.zeros(6, 3), torch.ones(5), clamped_uniform_knots(6), torch.zeros(4))


def test_fit_reproduces_a_spline_exactly_and_honours_loop_constraints():
    T, N = 48, 16
    knots = clamped_uniform_knots(N)
    rng = np.random.default_rng(4)
    w = rng.uniform(1, 5, (2, N))
    truth = rng.normal(size=(2, N, 3))
    dense = evaluate_nurbs(torch.tensor(truth), torch.tensor(w), knots, sample_times(T)).numpy()
    fitted = fit_nurbs(dense, w, knots, smoothing=0.0)
    np.testing.assert_allclose(fitted, truth, atol=1e-8)
    # A sinusoid of two whole cycles: the constrained fit loops in pose and frame velocity.
    s = sample_times(T)
    sine = np.stack([np.sin(4 * np.pi * s + 0.7), np.cos(4 * np.pi * s), 0 * s], -1)[None] * 0.8
    pose, vel = seam_rows(T)
    c = fit_nurbs(sine, np.ones((1, N)), knots, [(pose, 0.0), (vel, 0.0)])
    out = evaluate_nurbs(torch.tensor(c), torch.ones(1, N, dtype=torch.float64), knots, s).numpy()[0]
    assert np.abs(out[0] - out[-1]).max() < 1e-9
    assert np.abs((out[1] - out[0]) - (out[-1] - out[-2])).max() < 1e-9
    assert np.abs(out - sine[0]).max() < 0.05       # and still follows the sinusoid


@pytest.mark.parametrize("T, N", [(49, 16), (37, 9), (240, 84)])
def test_banded_normal_equations_match_the_dense_sums(T, N):
    """Visiting only each sample's knot span gives the dense Σ_t w_t R_t R_tᵀ and Σ_t w_t R_t v_t
    exactly, also where a sample falls on a knot (T = 49, N = 16: s = k/48 hits 1/13 of them)."""
    from pipeline.motion.nurbs import normal_equations, rational_basis

    rng = np.random.default_rng(T)
    knots = clamped_uniform_knots(N)
    R = rational_basis(rng.uniform(0.5, 3.0, (3, N)), knots, sample_times(T))
    sw = rng.uniform(0.0, 100.0, (3, T))
    v = rng.normal(size=(3, T, 3))
    H, g = normal_equations(R, sw, v)
    np.testing.assert_allclose(H, np.einsum("mtn,mt,mtk->mnk", R, sw, R), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g, np.einsum("mtn,mt,mtd->mnd", R, sw, v), rtol=1e-12, atol=1e-12)


def test_motion_init_round_trip(tmp_path):
    J, N, T = 4, 10, 12
    rng = np.random.default_rng(5)
    nurbs = NurbsMotion(rng.normal(size=(J, N, 3)), rng.uniform(1, 3, (J, N)), rng.normal(size=(N, 3)),
                        np.ones(N), clamped_uniform_knots(N))
    init = MotionInit(ActionSpec("walk", 1.2, 0.8, "left", 0.9, ["word 'walk'"]), nurbs,
                      ContactSchedule([2, 3], rng.random((T, 2)) > 0.5), True, ["a note"], T, 30, "biped", "walk")
    init.save(tmp_path / "init.npz")
    back = MotionInit.load(tmp_path / "init.npz")
    assert back.action == init.action and back.cyclic and back.notes == ["a note"]
    assert (back.frames, back.fps, back.morphology) == (T, 30, "biped")
    np.testing.assert_array_equal(back.contacts.planted, init.contacts.planted)
    rot0, root0 = init.nurbs.evaluate(T)
    rot1, root1 = back.nurbs.evaluate(T)
    assert rot1.shape == (T, J, 3) and root1.shape == (T, 3)
    torch.testing.assert_close(rot0, rot1)
    torch.testing.assert_close(root0, root1)
