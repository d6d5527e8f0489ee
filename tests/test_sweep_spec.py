"""Sweep specs and members: parsing, defaults, axes (eq. 2.18, anterior/posterior gradient,
any parameter key), deterministic shards, quasi-random designs, bad input. No kernel runs."""

from __future__ import annotations

import numpy as np
import pytest

from vfensemble.data import SWEEPS
from vfensemble.errors import SpecError
from vfensemble.model.params import apply_q, nominal
from vfensemble.plane.asymmetry import asymmetry_factors
from vfensemble.sweep import axis_points, load_spec, shard_members, spec_from_mapping

DEFAULT = SWEEPS / "default.toml"


def grid_doc(**over):
    doc = {"base": "nominal", "duration_ms": 60.0, "tail_ms": 30.0, "shard_members": 5,
           "axes": [{"key": "Q_R", "lo": 0.6, "hi": 1.0, "count": 3},
                    {"key": "ap", "values": [1.0, 2.0]},
                    {"key": "Ps", "mode": "absolute", "values": [0.006, 0.01]}]}
    doc.update(over)
    return doc


def test_default_spec_resolves():
    spec = load_spec(DEFAULT)
    assert spec.members == 52 * 25 * 5
    assert spec.n_shards == 26
    assert [a.name for a in spec.axes] == ["Q_R", "ap", "Ps"]
    assert spec.map_axes == ("Q_R", "ap")
    # The fingerprint is a function of the resolved content only.
    assert load_spec(DEFAULT).fingerprint == spec.fingerprint
    assert spec.to_dict()["axes"][0]["spacing"] == "log"


def test_grid_members_follow_eq_2_18_and_gradient():
    spec = spec_from_mapping(grid_doc(), "t.toml")
    assert spec.members == 12 and spec.n_shards == 3
    pts = axis_points(spec, 0, 12)
    # First axis slowest (C order of np.unravel_index).
    assert np.allclose(pts[:4, 0], 0.6) and np.allclose(pts[:, 2], [0.006, 0.01] * 6)
    ens, p1, ids = shard_members(spec, 1)
    assert list(ids) == [5, 6, 7, 8, 9]
    for row in range(len(ens)):
        q, g, ps_val = p1[row]
        ref = apply_q(nominal(), q_right=q)
        expo = np.arange(3) / 2 - 0.5
        ref = ref.replace(m=ref.m * g ** expo, k=ref.k * g ** expo, Ps=ps_val)
        np.testing.assert_allclose(ens.values[row], ref.to_vector(), rtol=1e-14)
    q = asymmetry_factors(ens)
    # On the symmetric nominal set: Q_lr = 1/Q (eq. 5.11, 2.18) and Q_ap = g (eq. 5.13).
    np.testing.assert_allclose(q["Q_lr"], 1.0 / p1[:, 0], rtol=1e-12)
    np.testing.assert_allclose(q["Q_ap"], p1[:, 1], rtol=1e-12)


def test_parameter_key_axis_touches_only_its_selection():
    doc = grid_doc(axes=[{"key": "k_R_up_2", "values": [0.5, 2.0]},
                         {"key": "d", "mode": "absolute", "values": [0.02]}])
    spec = spec_from_mapping(doc, "t.toml")
    ens, pts, _ = shard_members(spec, 0)
    k0 = nominal().k
    np.testing.assert_allclose(ens["k"][:, 1, 1, 1], k0[1, 1, 1] * pts[:, 0])
    mask = np.ones((2, 2, 3), bool)
    mask[1, 1, 1] = False
    np.testing.assert_array_equal(ens["k"][:, mask], np.broadcast_to(k0[mask], (2, 11)))
    assert np.all(ens["d"] == 0.02)


@pytest.mark.parametrize("sampling", ["sobol", "lhs"])
def test_quasi_random_shards_are_slices_of_one_design(sampling):
    doc = grid_doc(sampling=sampling, members=64, seed=7, shard_members=16,
                   axes=[{"key": "Q_R", "lo": 0.6, "hi": 1.0},
                         {"key": "Ps", "mode": "absolute", "lo": 0.004, "hi": 0.01,
                          "spacing": "log"}])
    spec = spec_from_mapping(doc, "t.toml")
    whole = axis_points(spec, 0, 64)
    np.testing.assert_array_equal(axis_points(spec, 16, 32), whole[16:32])
    assert np.all((whole[:, 0] >= 0.6) & (whole[:, 0] <= 1.0))
    assert np.all((whole[:, 1] >= 0.004) & (whole[:, 1] <= 0.01))
    # Both designs put exactly one point in each of the 64 strata of every axis.
    u = (whole[:, 0] - 0.6) / 0.4
    assert sorted(np.floor(u * 64).astype(int)) == list(range(64))
    other = spec_from_mapping(doc | {"seed": 8}, "t.toml")
    assert not np.array_equal(axis_points(other, 0, 64), whole)


def test_a_shard_of_a_huge_sweep_is_built_alone():
    doc = grid_doc(sampling="sobol", members=10**7, shard_members=100,
                   axes=[{"key": "Q_R", "lo": 0.6, "hi": 1.0}])
    spec = spec_from_mapping(doc, "t.toml")
    ens, _, ids = shard_members(spec, 54_321)
    assert len(ens) == 100 and ids[0] == 5_432_100


@pytest.mark.parametrize(("change", "needle"), [
    ({"axes": [{"key": "mass_R", "values": [1.0]}]}, "unknown parameter key 'mass_R'"),
    ({"axes": [{"key": "m_R", "values": []}]}, "is empty"),
    ({"axes": [{"key": "m_R", "lo": 0.5, "hi": 1.0, "count": 0}]}, "empty axis"),
    ({"axes": [{"key": "m_R", "lo": 0.5, "hi": 1.0, "count": -3}]}, "count = -3"),
    ({"axes": [{"key": "m_R", "lo": -0.5, "hi": 1.0, "count": 3}]}, "m_R_lo_1 = -0.00165"),
    ({"axes": [{"key": "m", "mode": "absolute", "values": [0.0, 0.003]}]}, "must be > 0"),
    ({"axes": [{"key": "Q_R", "lo": 0.0, "hi": 1.0, "count": 2}]}, "must be > 0"),
    ({"axes": []}, "at least one"),
    ({"sampling": "sobol", "axes": [{"key": "Q_R", "lo": 0.6, "hi": 1.0}]},
     "needs a member count"),
    ({"sampling": "sobol"}, "count is for grids"),
    ({"sampling": "halton"}, "sampling = 'halton'"),
    ({"shard_members": -1}, "shard_members = -1"),
    ({"duration_ms": 10.0, "tail_ms": 30.0}, "tail_ms = 30"),
    ({"colour": 1}, "unknown key 'colour'"),
    ({"base": "Z9"}, "base = 'Z9'"),
    # Absurd sizes: refused from the counts alone, naming the size and the budget.
    ({"axes": [{"key": "Q_R", "lo": 0.6, "hi": 1.0, "count": 10**10}]},
     "axes Q_R = 10000000000 grid values give 10000000000 members, over the limit of "
     "1000000000; their member table alone would need 1.76 TB"),
    ({"duration_ms": 1e7}, "one shard of 5 members x 20000000 samples x 6 channels needs "
     "4.8 GB, over the memory budget of 2 GB; at most 2 shard_members fit"),
    # Longer still, the step count itself exceeds what the kernel counts in 32 bits.
    ({"duration_ms": 1e9}, "duration_ms = 1e+09 at dt_ms = 0.01 is 99999999950 RK4 steps, "
     "over the kernel's 2147483646"),
    ({"shard_members": 10**6, "duration_ms": 1000.0, "axes": [
        {"key": "Q_R", "lo": 0.6, "hi": 1.0, "count": 10**6}]},
     "needs 108 GB, over the memory budget of 2 GB; at most 18601 shard_members fit"),
    ({"sampling": "lhs", "members": 10**9, "axes": [{"key": "Q_R", "lo": 0.6, "hi": 1.0}]},
     "holds its whole design of 1000000000 members x 1 axes (8 GB)"),
    # Strict types: an integer is an integer, a boolean is not a number.
    ({"axes": [{"key": "Q_R", "lo": 0.6, "hi": 1.0, "count": 3.0}]},
     "count = 3.0 must be an integer"),
    ({"shard_members": 2.5}, "shard_members = 2.5 must be an integer"),
    ({"seed": True}, "seed = True must be an integer"),
    ({"sampling": "sobol", "members": 64.0, "axes": [{"key": "Q_R", "lo": 0.6, "hi": 1.0}]},
     "members = 64.0 must be an integer"),
    ({"duration_ms": True}, "duration_ms = True must be a finite number"),
    ({"axes": [{"key": "Q_R", "lo": False, "hi": 1.0, "count": 2}]},
     "lo = False must be a finite number"),
    ({"axes": [{"key": "Q_R", "values": [0.9, True]}]}, "must be finite numbers"),
    ({"name": 5}, "name = 5 must be a non-empty string"),
    ({"axes": [{"key": "ap", "values": [1.0, 2.0], "fields": "mk"}]}, "fields = 'mk'"),
    ({"map": {"axes": "Q_R"}}, "map.axes = 'Q_R' must be a list"),
    # Physical ranges of the special axes.
    ({"axes": [{"key": "Q_R", "lo": 0.01, "hi": 1.0, "count": 2}]},
     "axes Q_R = [0.01, 1] leaves the allowed 0.1..10 of a frequency scaling Q"),
    ({"axes": [{"key": "ap", "values": [1.0, 1e6]}]},
     "axes ap = [1, 1e+06] leaves the allowed 0.1..10 of a dorsal/ventral gradient"),
])
def test_bad_specs_raise_one_line_naming_the_field(change, needle):
    with pytest.raises(SpecError) as exc:
        spec_from_mapping(grid_doc(**change), "bad.toml")
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("bad.toml") and needle in msg, msg


def test_huge_grid_axes_are_never_built_whole():
    """A shard of a 10^9-value axis computes its own values only; they equal the formula
    of Axis.grid_value_at (linspace/geomspace ending exactly on hi)."""
    doc = grid_doc(shard_members=4, axes=[{"key": "Q_R", "lo": 0.5, "hi": 2.0, "count": 10**9,
                                            "spacing": "log"}])
    spec = spec_from_mapping(doc, "t.toml")
    assert spec.members == 10**9
    pts = axis_points(spec, 10**9 - 4, 10**9)[:, 0]
    i = np.arange(10**9 - 4, 10**9)
    np.testing.assert_allclose(pts, 0.5 * 4.0 ** (i / (10**9 - 1)), rtol=1e-14)
    assert pts[-1] == 2.0
    small = spec_from_mapping(grid_doc(), "t.toml").axes[0]
    np.testing.assert_allclose(small.grid_values(), np.linspace(0.6, 1.0, 3), rtol=1e-15)


def test_missing_and_invalid_files(tmp_path):
    with pytest.raises(SpecError, match="no such file"):
        load_spec(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("axes = [\n")
    with pytest.raises(SpecError, match="invalid TOML"):
        load_spec(bad)


def test_map_settings_do_not_change_the_fingerprint():
    a = spec_from_mapping(grid_doc(), "t.toml")
    b = spec_from_mapping(grid_doc(map={"bins": [10, 12]}), "t.toml")
    c = spec_from_mapping(grid_doc(duration_ms=70.0), "t.toml")
    assert a.fingerprint == b.fingerprint != c.fingerprint
