"""examples/lanes_av_count.py's placement: k AVs on each lane of a multi-lane ring, spread evenly along it."""

import importlib.util
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
sys.path.insert(0, str(EXAMPLES))  # (it imports robust_training beside it, as when run from there)
SPEC = importlib.util.spec_from_file_location("lanes_av_count", EXAMPLES / "lanes_av_count.py")
assert SPEC is not None and SPEC.loader is not None
lanes_av_count = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(lanes_av_count)


@pytest.mark.parametrize("shift", [0.0, 1 / 3, 0.9])
@pytest.mark.parametrize("lanes, per_lane", [(2, 1), (2, 2), (2, 4), (2, 8), (3, 3)])
def test_each_lane_gets_its_avs_spread_along_it(lanes, per_lane, shift):
    n = 41 * lanes
    idx = lanes_av_count.av_indices(n, lanes, per_lane, shift)
    assert len(set(idx)) == len(idx) == lanes * per_lane and all(0 <= i < n for i in idx)
    for lane in range(lanes):  # vehicle i departs on lane i mod lanes (ringsumo.sumo.netgen)
        slots = sorted(i // lanes for i in idx if i % lanes == lane)
        assert len(slots) == per_lane
        spacing = [(b - a) % 41 for a, b in zip(slots, slots[1:] + slots[:1], strict=True)] if per_lane > 1 else [41]
        assert max(spacing) - min(spacing) <= 1  # evenly, to a vehicle
    if shift:  # another placement: every lane's AVs elsewhere
        assert set(idx) != set(lanes_av_count.av_indices(n, lanes, per_lane))


def test_placements_pool_into_a_t_interval():
    cells = [
        {"mean_gain": g, "min_gap": 1.0 + g, "min_ttc_s": t, "collisions": 0, "hard_brakings": 2}
        for g, t in ((0.2, 2.0), (0.3, None), (0.25, 1.5))
    ]
    s = lanes_av_count.pooled(cells)
    assert s["mean_gain"] == pytest.approx(0.25) and s["ci_low"] == pytest.approx(0.25 - 4.302653 * 0.05 / 3**0.5)
    assert s["min_gap"] == 1.2 and s["min_ttc_s"] == 1.5 and s["hard_brakings"] == 6
    assert lanes_av_count.verdict(s) == "gain" and lanes_av_count.verdict({**s, "collisions": 1}).startswith("FAILS")
    row = lanes_av_count.table_cells(s, lanes_av_count.verdict(s))
    assert row == "+0.250 | [+0.126, +0.374] | 1.20 | 1.50 | 0 | 6 | gain |", row
    wide = lanes_av_count.pooled([{**c, "mean_gain": g} for c, g in zip(cells, (0.1, 0.3, 0.2), strict=True)])
    assert lanes_av_count.verdict(wide) == "no clear difference"  # 0.2 +- 0.25: the interval spans 0


def test_too_many_avs_a_lane_is_refused_in_one_line():
    with pytest.raises(SystemExit, match=r"--per-lane: each must be an integer in \[1, 40\]"):
        lanes_av_count.av_indices(82, 2, 41)
