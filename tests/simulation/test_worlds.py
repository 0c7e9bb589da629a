"""Distributions: counts, compact non-overlapping piles placed afresh, custom files."""

import json

import numpy as np
import pytest
from scipy import ndimage

from harvester_common.errors import UserError
from sim.worlds import BUILTIN, get_distribution, load_distribution, make_layout


def pile_labels(grid):
    """Connected piles (8-neighbourhood), as ndimage labels them."""
    return ndimage.label(grid, structure=np.ones((3, 3)))


@pytest.mark.parametrize("name", list(BUILTIN))
def test_distribution_counts_and_non_overlap(name):
    d = BUILTIN[name]
    for seed in range(3):
        grid = make_layout(d, seed)
        assert grid.shape == (d.width, d.height)
        assert int(grid.sum()) == d.resources
        nx, ny = d.nest
        assert grid[nx, ny] == 0, "no resource lies on the nest"
        labels, n = pile_labels(grid)
        sizes = np.bincount(labels.ravel())[1:]
        # Piles never touch, so each multi-cell pile stays a blob of its own (a single resource
        # may lie next to one, as uniform resources do): merged piles would lower this count.
        multi = [s for s, c in d.piles if s > 1 for _ in range(c)]
        if multi:
            assert np.count_nonzero(sizes >= min(multi)) >= len(multi)
            assert sizes.max() >= max(multi)


def test_piles_are_exact_compact_blobs():
    d = BUILTIN["clustered"]
    grid = make_layout(d, 11)
    labels, n = pile_labels(grid)
    sizes = np.bincount(labels.ravel())[1:]
    for size, count in d.piles:
        if size > 1:
            assert np.count_nonzero(sizes == size) == count
    # compact: a 64-pile fits in a 10×10 box (a disc of radius ≈ 4.5)
    big = np.argmax(sizes) + 1
    xs, ys = np.nonzero(labels == big)
    assert np.ptp(xs) <= 9 and np.ptp(ys) <= 9


def test_layouts_are_fresh_and_reproducible():
    d = BUILTIN["clustered"]
    a, b, c = make_layout(d, 1), make_layout(d, 1), make_layout(d, 2)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_random_is_uniform_over_the_grid():
    d = BUILTIN["random"]
    counts = np.zeros(4)
    for seed in range(40):
        g = make_layout(d, seed)
        h = d.width // 2
        counts += [g[:h, :h].sum(), g[h:, :h].sum(), g[:h, h:].sum(), g[h:, h:].sum()]
    # quadrants differ in area by one row/column at most: expect ≈ a quarter each
    share = counts / counts.sum()
    assert np.all(np.abs(share - 0.25) < 0.02)


def test_custom_distribution_toml(tmp_path):
    f = tmp_path / "two.toml"
    f.write_text('name = "two"\ngrid = [60, 40]\npiles = [{size = 20, count = 2}, {size = 1, count = 10}]\n')
    d = load_distribution(f)
    assert (d.width, d.height, d.resources) == (60, 40, 50)
    g = make_layout(d, 3)
    assert g.shape == (60, 40) and g.sum() == 50


def test_custom_distribution_json_list_form(tmp_path):
    f = tmp_path / "d.json"
    f.write_text(json.dumps({"width": 50, "height": 50, "piles": [[9, 3], [1, 5]]}))
    d = get_distribution(str(f))
    assert d.resources == 32


@pytest.mark.parametrize("text,field", [
    ('grid = [60]\npiles = [[1, 2]]', "grid"),
    ('grid = [60, 60]', "piles"),
    ('grid = [60, 60]\npiles = [{size = 0, count = 2}]', "piles[0].size"),
    ('grid = [60, 60]\npiles = [{size = 3, count = "x"}]', "piles[0].count"),
    ('grid = [60, 60]\npiles = [{size = 3, cnt = 1}]', "cnt"),
    ('grid = [60, 60]\nheight = 3\npiles = [[1, 1]]\ncolour = 1', "colour"),
    ('grid = [20, 20]\npiles = [[1000, 1]]', "piles"),
    ('grid = [60, 60\n', "TOML"),
])
def test_bad_distribution_file_names_the_field(tmp_path, text, field):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(UserError, match=field.replace("[", r"\[").replace("]", r"\]")):
        load_distribution(f)


def test_unknown_distribution_name():
    with pytest.raises(UserError, match="unknown distribution"):
        get_distribution("spiral")
