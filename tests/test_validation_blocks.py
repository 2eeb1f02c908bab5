"""The multiscale method against one LBM solve of a block (multiscale.validation._blocks, issue 14)."""

import numpy as np
import pytest

from multiscale.validation import _blocks as B


@pytest.fixture(scope="module")
def tiled():
    """The validate case: 2 x 2 x 1 copies of one periodic Boolean cell (an exact periodic reference)."""
    return B.case_block()


def test_tiled_block_cells_are_copies(tiled):
    # voxelised once and cut: every cell is the same periodic cell, so its tensors agree to round-off
    k = tiled.k_cells.reshape(-1, 3, 3)
    assert np.abs(k - k[0]).max() <= 1e-12 * np.abs(k[0]).max()
    assert tiled.voxel_size == pytest.approx(B.CASE_CELL_D50 * B.CASE_D50 / 12)
    assert tiled.cells == (2, 2, 1) and 0.3 < tiled.porosity < 0.6


def test_periodic_pairing_is_exact_on_a_periodic_block(tiled):
    # the block is the periodic medium of period one cell: its LBM tensor is the cell's, and the
    # periodic FEM of a uniform field returns that field
    result = tiled.results["periodic"]
    assert result.fem_bc == "periodic" and result.converged
    assert result.max_error <= B.CASE_TOLERANCE
    np.testing.assert_allclose(result.k_upscaled, result.k_block, rtol=1e-6, atol=1e-6 * np.abs(result.k_block).max())
    # SI: the block's k is of the order of Kozeny-Carman's (d50^2 n^3 / (180 (1 - n)^2)): within a factor
    # of 10, as a cell of 2 d50 is too small to be representative (measured 1.6x to 7.3x, k_xx the most)
    from multiscale.upscale import kozeny_carman

    kc = float(kozeny_carman(tiled.porosity, B.CASE_D50))
    assert kc / 10 < np.diag(result.k_block).min() <= np.diag(result.k_block).max() < 10 * kc


def test_swapped_fem_condition_fails_the_tolerance(tiled):
    # FEM no-flow on the same field differs by the cells' off-diagonal terms: the tolerance catches it
    from multiscale.upscale import effective_permeability

    no_flow = effective_permeability(tiled.k_cells, tiled.cell_size, bc="no-flow", refine=4).k_eff
    block = tiled.results["periodic"].k_block
    errors = np.abs(np.diag(no_flow) / np.diag(block) - 1)
    assert errors.max() > 100 * B.CASE_TOLERANCE


def test_validate_case_passes():
    from multiscale.validation import run_cases

    (row,) = run_cases(["blocks_periodic_2x2"])
    assert row["pass"] and row["error"] <= B.CASE_TOLERANCE


def test_boolean_packing_porosity_and_tiles():
    packing = B.boolean_packing((1.0, 1.0, 1.0), 0.1, 0.5, seed=1, tiles=(2, 1, 1))
    assert packing.n % 2 == 0 and np.all(packing.box_hi == [2.0, 1.0, 1.0]) and packing.periodic.all()
    half = packing.n // 2
    np.testing.assert_allclose(packing.x[half:] - packing.x[:half], np.tile([1.0, 0.0, 0.0], (half, 1)))
    from multiscale.voxel import porosity, voxelize

    # Boolean model: E[porosity] = exp(-lambda E[V]) = 0.5; about 2,000 grains, so within a few %
    big = B.boolean_packing((1.0, 1.0, 1.0), 0.1, 0.5, seed=2)
    assert porosity(voxelize(big, (0, 0, 0), (1, 1, 1), 0.01)) == pytest.approx(0.5, abs=0.03)


@pytest.mark.parametrize("kwargs,match", [
    ({"cells": (2, 2, 2)}, "cells"), ({"cell_size": -1.0}, "cell_size"), ({"walls": "staircase"}, "walls"),
    ({"pairings": ("linear",)}, "pairings"), ({"voxels_per_d50": 1}, "voxels_per_d50")])
def test_bad_arguments_name_the_key(kwargs, match):
    packing = B.boolean_packing((1.0, 1.0, 1.0), 0.5, 0.5, seed=0)
    args = {"cells": (2, 2, 1), "cell_size": 0.5, **kwargs}
    with pytest.raises(ValueError, match=match):
        B.compare_block(packing, (0, 0, 0), args.pop("cells"), args.pop("cell_size"), **args)
