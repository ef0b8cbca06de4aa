"""The chain's generated pose and Jacobian (`Chain.compiled`) against its plain-Python statement, number for number."""

from __future__ import annotations

import numpy as np
import pytest

from armforge.arrangement import Arrangement
from armforge.catalog import load_catalog
from armforge.reach.chain import Chain

HEBI = load_catalog("hebi-x")
ARMS = [
    ["X5-1", ("X5-link", (0.3, 1.0)), "X5-9", "X5-light-right", "X5-4", ("X5-link", (0.2, 2.5)), "gripper"],
    ["X8-9", "X5-heavy-left-outside", "X5-1", "X5-link-0.25-twist", "X5-1", "gripper"],
    ["X5-1", "X5-light-left", "X5-4", ("X5-link", (0.32, 0.0)), "X5-1", "X5-light-left", "gripper"],
    ["X8-16", "X5-heavy-right-inside", "X8-9", "X5-link-0.5", "X5-4", "X5-heavy-left-inside", "X5-1", "gripper"],
]


def _inputs(chain: Chain, rng: np.random.Generator) -> list[list[float]]:
    n = chain.n_joints + 2 * chain.n_links
    out = [[0.0] * n, [float(v) for v in np.round(rng.uniform(-3, 3, n))]]  # zeros and whole numbers too
    out += [rng.uniform(-3, 3, n).tolist() for _ in range(30)]
    return out


@pytest.mark.parametrize("fixed", [False, True])
@pytest.mark.parametrize("names", ARMS)
def test_compiled_chain_gives_the_same_numbers(names: list, fixed: bool) -> None:
    chain = Chain(Arrangement.from_names(HEBI, names))
    if fixed:
        chain.fix_links()
    rng = np.random.default_rng(1)
    n = chain.n_joints + 2 * chain.n_links
    for columns in [(), (2,), (0, 2)]:
        compiled = chain.compiled(columns)
        assert chain.compiled(columns) is compiled  # made once per chain and columns
        for x in _inputs(chain, rng):
            assert compiled.pose(x) == tuple(chain.pose_floats(x)[:2])
            pos, rot, turns = chain.pose_floats(x, jacobian=True)
            assert compiled.pose_jacobian(x) == (pos, rot, Chain.jacobian_floats(n, pos, rot, turns, columns))


def test_compiled_chains_of_one_shape_share_code_but_not_constants() -> None:
    # Two fixed-link chains of one topology: the same generated factory, each with its own numbers.
    a = Chain(Arrangement.from_names(HEBI, ARMS[2]))
    b = Chain(Arrangement.from_names(HEBI, [*ARMS[2][:3], ("X5-link", (0.11, 1.3)), *ARMS[2][4:]]))
    a.fix_links()
    b.fix_links()
    x = [0.3, -0.7, 1.1]
    assert a.compiled().pose(x) == tuple(a.pose_floats(x)[:2])
    assert b.compiled().pose(x) == tuple(b.pose_floats(x)[:2])
    assert a.compiled().pose(x) != b.compiled().pose(x)


def test_cholesky_is_numpys_and_refuses_what_is_not_positive_definite() -> None:
    from armforge.reach.chain import _cholesky

    rng = np.random.default_rng(2)
    for n in (1, 5, 12, 30):
        a = rng.normal(size=(n + 3, n))
        spd = a.T @ a + 1e-3 * np.eye(n)
        assert np.array_equal(_cholesky(spd), np.linalg.cholesky(spd))
    with pytest.raises(np.linalg.LinAlgError):
        _cholesky(np.array([[1.0, 2.0], [2.0, 1.0]]))


@pytest.mark.parametrize("names", ARMS[:2])
def test_jacobian_rows_are_the_laid_out_and_scaled_rows(names: list) -> None:
    # One goal's rows of the task fit's Jacobian: zeros around its joint angles' columns, axis rows scaled.
    chain = Chain(Arrangement.from_names(HEBI, names))
    nj = chain.n_joints
    rng = np.random.default_rng(3)
    for columns, scale in [((), 0.0), ((2,), 0.1146), ((0, 2), 2.5)]:
        make_rows = chain.jacobian_rows(columns, 2 * nj, nj, scale)
        for x in _inputs(chain, rng)[:8]:
            rows = chain.compiled(columns).pose_jacobian(x)[2]
            expected = [[0.0] * (2 * nj) + [v * scale if i >= 3 else v for v in row][:nj] + [0.0] * nj
                        + [v * scale if i >= 3 else v for v in row][nj:] for i, row in enumerate(rows)]
            assert make_rows(x) == expected


@pytest.mark.parametrize("names", ARMS[:2])
def test_goal_residual_is_the_pose_minus_the_goal(names: list) -> None:
    chain = Chain(Arrangement.from_names(HEBI, names))
    rng = np.random.default_rng(4)
    target = [0.3, -0.1, 0.25]
    for columns, wanted, scale in [((), [], 0.0), ((2,), [[0.0, 0.0, -1.0]], 0.1146),
                                   ((0, 2), [[1.0, 0.0, 0.0], [0.0, 0.6, -0.8]], 2.5)]:
        rows = chain.goal_residual(target, columns, wanted, scale)
        for x in _inputs(chain, rng)[:8]:
            pos, rot = chain.compiled().pose(x)
            expected = [pos[0] - target[0], pos[1] - target[1], pos[2] - target[2]]
            for c, w in zip(columns, wanted, strict=True):
                expected += [(rot[c] - w[0]) * scale, (rot[3 + c] - w[1]) * scale, (rot[6 + c] - w[2]) * scale]
            assert rows(x) == expected


def test_divided_rows_are_the_orientation_stages() -> None:
    # The orientation stage's residual and Jacobian: position rows / tolerance_m, axis rows / tolerance (rad).
    chain = Chain(Arrangement.from_names(HEBI, ARMS[1]))
    chain.fix_links()
    tm, ta = 0.02, 0.1745
    target, wanted = [0.2, 0.1, 0.3], [[0.0, 0.0, -1.0]]
    rows = chain.goal_residual(target, (2,), wanted, 0.0, (tm, ta))
    jacobian = chain.jacobian_rows((2,), 0, 0, 0.0, (tm, ta))
    for x in _inputs(chain, np.random.default_rng(5))[:8]:
        pos, rot, jac = chain.compiled((2,)).pose_jacobian(x)
        assert rows(x) == [(pos[i] - target[i]) / tm for i in range(3)] + [(rot[3 * i + 2] - wanted[0][i]) / ta
                                                                            for i in range(3)]
        expected = np.array(jac)
        expected[:3] /= tm
        expected[3:] /= ta
        assert np.array(jacobian(x)).tolist() == expected.tolist()
