"""tools/simulate_settings.py --frames: the frames beside a setting's shard are the very
observation its features were read from, in whole pixels; a folder written with them is
not silently resumed without them."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
TOOL = ROOT / "tools" / "simulate_settings.py"


def _tool():
    spec = importlib.util.spec_from_file_location("simulate_settings", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_frames_are_the_observation_the_features_read(tmp_path: Path) -> None:
    from vfensemble.posterior.settings import GLOTTAL_LENGTH_CM, get_setting

    tool = _tool()
    setting = get_setting("rec_base")
    meta = {"seed": 5, "prior": "population", "shard_members": 24, "members": 24,
            "frames": True}
    for d in ("members", setting.name):
        (tmp_path / d).mkdir()
    tool.run_shard(tmp_path, meta, 0, [setting])
    rows = pd.read_parquet(tmp_path / setting.name / "shard-00000.parquet")
    px = np.load(tmp_path / setting.name / "frames-00000.npy")
    assert len(rows) > 0
    assert px.dtype == np.int16 and px.shape == (len(rows), setting.frames, 6)
    cm = px * (GLOTTAL_LENGTH_CM / rows["glottal_px"].to_numpy())[:, None, None]
    names = list(setting.feature_names)
    again = setting.features(cm, rows["frame_rate_hz"].to_numpy())
    np.testing.assert_allclose(again, rows[names].to_numpy(), rtol=1e-7, atol=1e-9)


def test_a_frames_folder_is_not_resumed_without_frames(tmp_path: Path) -> None:
    out = tmp_path / "gen"
    out.mkdir()
    tool = _tool()
    from vfensemble.posterior.check import prior_sha256
    from vfensemble.posterior.settings import FINE_HZ

    (out / "settings.json").write_text(json.dumps({
        "seed": 2027, "prior": "population", "prior_sha256": prior_sha256("population"),
        "shard_members": 100, "members": 100, "fine_hz": FINE_HZ, "dt_ms": tool.DT_MS,
        "sustain_ms": tool.SUSTAIN_MS, "frames": True}))
    res = subprocess.run([sys.executable, str(TOOL), str(out), "--members", "100",
                          "--settings", "rec_base"], capture_output=True, text=True)
    assert res.returncode != 0
    assert "settings.json" in res.stderr and "frames" in res.stderr
    assert not (out / "members").exists()

