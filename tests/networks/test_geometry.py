"""SE(2) algebra and the mapper's warps: known patches land on the right cells for known poses."""

import math

import numpy as np
import pytest
import torch

from shared.networks.geometry import (
    accumulate,
    compose,
    np_compose,
    np_relative,
    register,
    relative,
    warp_egocentric,
    window_cells,
    wrap,
)

ROWS, COLS, RES = 8, 10, 0.25  # patch of 0.25 m cells
M, EXTENT = 48, 12.0  # map of 0.25 m cells: one patch cell, one map cell
W = window_cells(ROWS, COLS, RES, EXTENT / M)


def rand_poses(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.cat([torch.rand(n, 2, generator=g) * 10 + 1, (torch.rand(n, 1, generator=g) - 0.5) * 6.2], 1)


def test_compose_relative_are_inverse_and_accumulate_is_the_chain():
    a, b = rand_poses(16, 0).double(), rand_poses(16, 1).double()
    d = relative(a, b)
    back = compose(a, d)
    assert torch.allclose(back[:, :2], b[:, :2], atol=1e-9)
    assert torch.allclose(wrap(back[:, 2] - b[:, 2]), torch.zeros(16, dtype=torch.float64), atol=1e-9)
    motions = torch.randn(4, 7, 3, dtype=torch.float64) * torch.tensor([0.3, 0.1, 0.4], dtype=torch.float64)
    motions[:, 5:] = 0  # padding: zero motion keeps the pose
    start = rand_poses(4, 2).double()
    chain = accumulate(start, motions)
    p = start
    for t in range(7):
        p = compose(p, motions[:, t])
        assert torch.allclose(chain[:, t, :2], p[:, :2], atol=1e-9)
        assert torch.allclose(wrap(chain[:, t, 2] - p[:, 2]), torch.zeros(4, dtype=torch.float64), atol=1e-9)
    assert torch.equal(chain[:, 5], chain[:, 6])
    # numpy twins agree with torch
    an, bn = a.numpy(), b.numpy()
    assert np.allclose(np_relative(an, bn), d.numpy(), atol=1e-9)
    assert np.allclose(np_compose(an, d.numpy())[:, :2], bn[:, :2], atol=1e-9)


def one_cell_patch(i, j):
    patch = torch.zeros(1, 2, ROWS, COLS)
    patch[0, :, i, j] = 1.0
    return patch


def robot_frame(i, j):
    """(forward, right) of patch cell (i, j)'s centre."""
    return (ROWS - i - 0.5) * RES, (j + 0.5 - COLS / 2) * RES


@pytest.mark.parametrize("theta", [0.0, math.pi / 2, math.pi, -math.pi / 2, 0.3, 2.5, -2.0])
@pytest.mark.parametrize("cell", [(0, 0), (3, 7), (7, 5)])
def test_register_puts_a_known_patch_cell_on_the_right_map_cell(theta, cell):
    i, j = cell
    f, r = robot_frame(i, j)
    target_rc = (20, 27)  # choose the map cell, then the robot pose that sees the patch cell there
    target = np.array([(target_rc[1] + 0.5) * RES, (target_rc[0] + 0.5) * RES])
    c, s = math.cos(theta), math.sin(theta)
    robot = target - np.array([c * f - s * r, s * f + c * r])
    pose = torch.tensor([[robot[0], robot[1], theta]], dtype=torch.float32)
    out = register(one_cell_patch(i, j), pose, torch.zeros(1, dtype=torch.long), 1, M, EXTENT, RES, W, 2)[0]
    assert out.shape == (2, M, M)
    assert divmod(int(out[0].argmax()), M) == target_rc
    # bilinear samples a quarter cell off the centre (2 per side): an isolated cell registers at ~0.75^2
    assert 0.3 < float(out[0].max()) < 0.7 and float(out[1][target_rc]) > 0.3
    r0, c0 = target_rc
    near = out[:, r0 - 1 : r0 + 2, c0 - 1 : c0 + 2]
    assert float(out.sum() - near.sum()) < 1e-5  # nothing lands further than the neighbouring cells


def test_register_fuses_per_batch_element_and_drops_what_leaves_the_map():
    patch = one_cell_patch(3, 5).repeat(3, 1, 1, 1)
    poses = torch.tensor([[3.0, 3.0, 0.0], [8.0, 8.0, 1.0], [-5.0, 3.0, 0.0]])  # the third sits off the map
    out = register(patch, poses, torch.tensor([0, 0, 1]), 2, M, EXTENT, RES, W, 2)
    assert out.shape == (2, 2, M, M)
    assert float(out[0, 0].sum()) > 1.8 and float(out[1].sum()) == 0.0


def test_register_is_differentiable_in_patch_and_pose():
    patch = torch.rand(2, 2, ROWS, COLS, requires_grad=True)
    pose = torch.tensor([[4.0, 5.0, 0.4], [6.0, 4.0, -1.2]], requires_grad=True)
    out = register(patch, pose, torch.tensor([0, 1]), 2, M, EXTENT, RES, W, 2)
    (out * torch.rand_like(out)).sum().backward()
    assert patch.grad.abs().sum() > 0 and pose.grad.abs().sum() > 0
    assert torch.isfinite(patch.grad).all() and torch.isfinite(pose.grad).all()


def test_warp_egocentric_moves_the_previous_view_by_the_motion():
    i, j = 2, 4
    prev = one_cell_patch(i, j)
    f, r = robot_frame(i, j)
    for motion in ([2 * RES, 0.0, 0.0], [RES, -RES, 0.0], [0.0, 0.0, math.radians(20)], [0.5, 0.25, -0.4]):
        m = torch.tensor([motion])
        out = warp_egocentric(prev, m, RES)[0, 0]
        # the point (f, r) of the previous frame, seen from the current one: relative(motion, point)
        cur = np_relative(np.array(motion), np.array([f, r, 0.0]))
        ei, ej = ROWS - cur[0] / RES - 0.5, cur[1] / RES + COLS / 2 - 0.5
        w = out / out.sum()  # the bilinear spread of the cell: its centroid is where the point went
        gi = float((w.sum(1) * torch.arange(ROWS)).sum())
        gj = float((w.sum(0) * torch.arange(COLS)).sum())
        assert abs(gi - ei) < 0.3 and abs(gj - ej) < 0.3, (motion, (gi, gj), (ei, ej))
    assert torch.allclose(warp_egocentric(prev, torch.zeros(1, 3), RES), prev, atol=1e-6)  # no motion: the same
