"""Parameter sets: nominal values, subjects and errata, presets, TOML, validation, ensembles."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from vfensemble.errors import ParameterError
from vfensemble.model.ensemble import Ensemble
from vfensemble.model.params import (
    ParameterSet,
    apply_q,
    layout,
    load_toml,
    nominal,
    preset,
    read_subjects,
    subject,
    subject_ids,
    to_toml,
)


def test_nominal_matches_thesis_eq_3_10():
    ps = nominal()
    assert ps.n == 3 and ps.body == "moving" and ps.aero == "global"
    np.testing.assert_allclose(ps.m, 0.0033)
    np.testing.assert_allclose(ps.k[:, 0], 0.0017)
    np.testing.assert_allclose(ps.k[:, 1], 0.0012)
    np.testing.assert_allclose(ps.b_open[:, 0], 1.9e-3, rtol=1e-12)
    np.testing.assert_allclose(ps.b_open[:, 1], 1.6e-3, rtol=1e-12)
    np.testing.assert_allclose(ps.b_body, 0.0283, rtol=1e-12)
    np.testing.assert_allclose(ps.c, 3 * ps.k)
    np.testing.assert_allclose(ps.kappa[:, 0], 0.0083)
    np.testing.assert_allclose(ps.kappa[:, 1], 0.0058)
    np.testing.assert_allclose(ps.d[1, 0], [0.0045, 0.018, 0.032])
    np.testing.assert_allclose(ps.d[0, 1], [0.00447, 0.0179, 0.0313])
    # ζ implied by the printed b: 0.4 for the cover, 0.2 for the body (docs/model.md, eq. 3.10)
    np.testing.assert_allclose(ps.zeta_open[:, 0], 0.4, atol=0.002)
    np.testing.assert_allclose(ps.zeta_body, 0.2, atol=0.001)
    assert ps.Ps == 0.008


def test_subject_reading_convention():
    h1 = subject("H1")
    nom = nominal()
    # m factor of segment 3 of the left fold (0.989) applies to both layers
    np.testing.assert_allclose(h1.m[0, :, 2], 0.989 * 0.0033)
    np.testing.assert_allclose(h1.k[1, 1, 2], 0.67 * 0.0012)
    np.testing.assert_allclose(h1.kappa[0, :, 3], 0.733 * nom.kappa[0, :, 3])
    # c = 0.5 k_nominal of the layer (eq. 5.7) by default, 0.5 · 3k on request
    np.testing.assert_allclose(h1.c[:, 0], 0.5 * 0.0017)
    np.testing.assert_allclose(subject("H1", collision="3k").c[:, 0], 1.5 * 0.0017)
    np.testing.assert_allclose(h1.zeta_open, 0.4)
    np.testing.assert_allclose(h1.zeta_closed, 0.8)
    np.testing.assert_allclose(h1.zeta_body, 0.2)
    np.testing.assert_allclose(subject("H1", body_damping="printed").zeta_body, 0.4)
    assert h1.d[0, 1, 0] == 0.0019 and h1.Ps == 0.012
    np.testing.assert_allclose(h1.m_body, nom.m_body)
    assert h1.meta["group"] == "healthy"
    assert len(subject_ids()) == 14


def test_errata_layer_is_switchable():
    assert subject("P2").m[1, 0, 2] == pytest.approx(1.188 * 0.0033)
    assert subject("P2", errata=False).m[1, 0, 2] == pytest.approx(1.888 * 0.0033)
    assert subject("N2").d[1, 1, 0] == pytest.approx(0.0419)
    assert subject("N2", errata=False).d[1, 1, 0] == pytest.approx(0.419)
    assert read_subjects(errata=False).at["N2", "d_R_up_1"] == 0.419


def test_unknown_subject_names_the_id():
    with pytest.raises(ParameterError, match="'Z9'"):
        subject("Z9")


def test_two_mass_preset_steinecke_herzel():
    ps = preset("two-mass")
    assert ps.n == 1 and ps.body == "fixed"
    np.testing.assert_allclose(ps.m[:, :, 0], [[0.125, 0.025]] * 2)
    np.testing.assert_allclose(ps.k[:, :, 0], [[0.08, 0.008]] * 2)
    np.testing.assert_allclose(ps.kappa_s, 0.025)
    np.testing.assert_allclose(ps.b_open, 0.02, rtol=1e-12)
    np.testing.assert_allclose(ps.d, 0.05 / 2.8)
    assert ps.L[0] == 1.4 and ps.w[0] == 0.25 and ps.Ps == 0.008
    # The paper's collision c a / (2 l) with c = 3k is the family's c g with c = 1.5 k
    # (a = l g); two-mass-c-g keeps c = 3 k in the family's form, twice the force.
    np.testing.assert_allclose(ps.c, 1.5 * ps.k)
    np.testing.assert_allclose(preset("two-mass-c-g").c, 3.0 * ps.k)
    q = preset("two-mass", q=0.5)
    # eq. 2.18: right fold k × Q, m ÷ Q; r unchanged
    np.testing.assert_allclose(q.k[1], 0.5 * ps.k[1])
    np.testing.assert_allclose(q.m[1], ps.m[1] / 0.5)
    np.testing.assert_allclose(q.k[0], ps.k[0])
    np.testing.assert_allclose(q.b_open, 0.02, rtol=1e-12)


@pytest.mark.parametrize("name", ["two-mass", "two-mass-c-g", "three-mass", "multi-mass",
                                  "seven-mass"])
def test_presets_build(name):
    ps = preset(name)
    assert ps.to_vector().shape == (layout(ps.n).size,)


def test_apply_q_rejects_bad_q():
    with pytest.raises(ParameterError, match="q_right"):
        apply_q(nominal(), q_right=-1.0)


@pytest.mark.parametrize("field,value,match", [
    ("m", -1.0, "m_L_lo_1 = -1 must be > 0"),
    ("k", 0.0, "k_L_lo_1 = 0 must be > 0"),
    ("L", np.nan, "L_1 = nan must be finite"),
    ("w", -0.1, "w_1 = -0.1 must be > 0"),
    ("c", -1.0, "c_L_lo_1 = -1 must be >= 0"),
])
def test_validation_names_field_and_value(field, value, match):
    ps = nominal()
    arr = np.array(getattr(ps, field), dtype=float)
    arr.flat[0] = value
    with pytest.raises(ParameterError, match=match):
        ps.replace(**{field: arr})


def test_validation_of_shapes_and_n():
    with pytest.raises(ParameterError, match="expected shape"):
        nominal().replace(k=np.ones((2, 2, 2)))
    with pytest.raises(ParameterError, match="n >= 1"):
        nominal().replace(m=np.ones((2, 2, 0)))
    with pytest.raises(ParameterError, match="n"):
        layout(0)


def test_toml_round_trip_and_factors(tmp_path):
    h1 = subject("H1")
    p = tmp_path / "h1.toml"
    p.write_text(to_toml(h1))
    back = load_toml(p)
    np.testing.assert_array_equal(back.to_vector(), h1.to_vector())
    q = tmp_path / "q.toml"
    q.write_text('base = "nominal"\naero = "segment"\n[factors]\nm_R = 1.2\n'
                 'k_L_up = [1.0, 1.1, 1.0]\n[absolute]\nPs = 0.01\nd_L_lo_2 = 0.02\n')
    ps = load_toml(q)
    assert ps.aero == "segment" and ps.Ps == 0.01
    np.testing.assert_allclose(ps.m[1], 1.2 * 0.0033)
    np.testing.assert_allclose(ps.m[0], 0.0033)
    np.testing.assert_allclose(ps.k[0, 1], [0.0012, 0.00132, 0.0012])
    np.testing.assert_allclose(ps.k[1, 1], 0.0012)
    assert ps.d[0, 0, 1] == 0.02


@pytest.mark.parametrize("text,match", [
    ('base = "nominal"\nbogus = 1\n', "unknown key 'bogus'"),
    ('base = "nominal"\n[factors]\nmass = 1.0\n', "unknown parameter key 'mass'"),
    ('base = "nominal"\n[factors]\nk = [1.0, 2.0]\n', r"\[factors\] k"),
    ('base = "nominal"\n[absolute]\nm_L = -1.0\n', "m_L_lo_1 = -1 must be > 0"),
    ('base = "nominal"\n[absolute]\nPs = "high"\n', "Ps"),
    ('[absolute]\nm = 0.003\n', "missing key 'k'"),
    ('base = "nominal"\naero = "local"\n', "aero"),
    ('base = "Q7"\n', "base = 'Q7'"),
    ('base = "nominal"\n[factors\n', "invalid TOML"),
    # strict types: an integer is an integer, a boolean is not a number
    ('[absolute]\nn = "three"\n', "n = 'three' must be an integer"),
    ('[absolute]\nn = 2.7\n', "n = 2.7 must be an integer"),
    ('[absolute]\nn = true\n', "n = True must be an integer"),
    ('[absolute]\nn = 1000\n', "n = 1000 is outside the allowed range 1..64"),
    ('base = "nominal"\n[absolute]\nn = 5\n', "differs from base = 'nominal'"),
    ('base = "nominal"\n[absolute]\nPs = true\n', "Ps = True is not a number"),
    ('base = "nominal"\n[factors]\nm = [1, false, 1]\n', "is not a number"),
    ('base = "nominal"\nname = 7\n', "name = 7 must be a string"),
    # physical ranges: refuse what cannot be a larynx
    ('base = "nominal"\n[absolute]\nd = 5\n', r"d_L_lo_1 = 5 is outside the physical range"),
    ('base = "nominal"\n[absolute]\nPs = 1e6\n', r"Ps = 1e\+06 is outside the physical"),
    ('base = "nominal"\n[factors]\nm = 1e5\n', "m_L_lo_1 = 330 is outside"),
])
def test_toml_errors_name_the_key(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ParameterError, match=match):
        load_toml(p)


def test_unusual_values_warn_and_typed_values_load(tmp_path):
    from vfensemble.errors import VfWarning

    p = tmp_path / "loud.toml"
    p.write_text('base = "nominal"\n[absolute]\nPs = 0.06\nd_R = 0\n')
    with pytest.warns(VfWarning, match=r"Ps = 0.06 is unusual \(\|Ps\| > 0.05"):
        ps = load_toml(p)
    assert ps.Ps == 0.06 and np.all(ps.d[1] == 0.0)  # an int 0 is a number
    p.write_text('base = "nominal"\n[absolute]\nPs = 0.01\n')
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_toml(p).Ps == 0.01  # nothing unusual, no warning


def test_subject_ids_are_case_insensitive():
    lower, upper = subject("p2"), subject("P2")
    assert lower.name == "P2"
    np.testing.assert_array_equal(lower.to_vector(), upper.to_vector())


def test_every_shipped_set_is_plausible():
    """The refusal bounds lie outside every preset and subject (none warns either)."""
    import warnings

    from vfensemble.model.params import PRESETS, check_plausible

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for ps in [preset(p) for p in PRESETS] + [subject(s) for s in subject_ids()]:
            check_plausible(ps, ps.name)


def test_missing_toml_file(tmp_path):
    with pytest.raises(ParameterError, match="no such file"):
        load_toml(tmp_path / "absent.toml")


def test_ensemble_views_and_members():
    sets = [nominal(), subject("H1"), subject("U4")]
    ens = Ensemble.from_sets(sets)
    assert len(ens) == 3 and ens["m"].shape == (3, 2, 2, 3)
    np.testing.assert_array_equal(ens["k"][2], sets[2].k)
    np.testing.assert_array_equal(ens.member(1).to_vector(), sets[1].to_vector())
    assert ens.names == ["nominal", "H1", "U4"]


def test_ensemble_from_factor_frame_equals_subjects():
    df = read_subjects()
    ens = Ensemble.from_factors(df)
    for i, sid in enumerate(df.index):
        np.testing.assert_array_equal(ens.member(i).to_vector(), subject(sid).to_vector())


def test_ensemble_from_frame_and_arrays(rng):
    base = nominal()
    df = pd.DataFrame({"m_R_lo_1": [0.003, 0.004], "Ps": [0.01, 0.012]})
    ens = Ensemble.from_frame(df, base=base)
    assert ens["m"][1, 1, 0, 0] == 0.004 and ens["Ps"][0] == 0.01
    assert ens["m"][1, 0, 0, 0] == base.m[0, 0, 0]
    with pytest.raises(ParameterError, match="unknown column 'mass'"):
        Ensemble.from_frame(pd.DataFrame({"mass": [1.0]}), base=base)
    m = base.m[None] * rng.uniform(0.8, 1.2, (5, 2, 2, 3))
    arr = Ensemble.from_arrays(3, base=base, m=m)
    np.testing.assert_array_equal(arr["m"], m)
    with pytest.raises(ParameterError, match="member 3: k_R_up_2 = -1"):
        k = np.tile(base.k, (5, 1, 1, 1))
        k[3, 1, 1, 1] = -1.0
        Ensemble.from_arrays(3, base=base, k=k)


def test_ensemble_parquet_round_trip(tmp_path):
    ens = Ensemble.from_sets([preset("two-mass", q=0.7), preset("two-mass")])
    path = ens.to_parquet(tmp_path / "e.parquet")
    back = Ensemble.read_parquet(path)
    assert (back.n, back.body, back.aero) == (1, "fixed", "global")
    np.testing.assert_array_equal(back.values, ens.values)
    assert back.names == ens.names


def test_ensemble_rejects_mixed_models():
    with pytest.raises(ParameterError, match="member 1"):
        Ensemble.from_sets([nominal(), preset("two-mass")])


def test_mirrored_swaps_folds():
    p1 = subject("P1")
    mir = p1.mirrored()
    np.testing.assert_array_equal(mir.m[0], p1.m[1])
    np.testing.assert_array_equal(mir.d[1], p1.d[0])
    assert isinstance(mir, ParameterSet)


def test_public_api_names_resolve():
    import vfensemble
    import vfensemble.plane.classify  # noqa: F401  (a loaded submodule must not shadow an export)
    import vfensemble.sweep  # noqa: F401

    for name in vfensemble.__all__:
        assert callable(getattr(vfensemble, name)), name
