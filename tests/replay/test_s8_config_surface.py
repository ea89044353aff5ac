"""tcal.toml's `surface` (session 8): a FIT.json of several fits named as the project's `tire` needs the fit it
means; `tcal config` flags the file without one, and the key qualifies only the tcal.toml's own tire."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers import run_cli

from tcal.toolkit.config import config_values
from tcal.toolkit.errors import TcalError

FIT = {"format": "tcal.fit/1", "fits": {
    "gravel": {"B": 8.0, "C": 1.6, "D": 0.7, "E": 0.5, "kappa_peak": 0.2, "mu_peak": 0.7},
    "clay": {"B": 4.0, "C": 1.6, "D": 0.5, "E": 0.5, "kappa_peak": 0.4, "mu_peak": 0.5}}}


@pytest.fixture()
def project(tmp_path: Path) -> Path:
    from tcal.fit.tire_io import load_tire

    (tmp_path / "fits.json").write_text(json.dumps(FIT))
    try:  # the fixture's FIT.json must be one the commands read (else the tests below prove nothing)
        load_tire(tmp_path / "fits.json", surface="gravel")
    except TcalError as exc:  # pragma: no cover - a format change
        pytest.skip(f"hand-written FIT.json not readable: {exc}")
    (tmp_path / "log.blf").write_bytes(b"")
    return tmp_path


def test_surface_comes_with_the_tcal_toml_tire(project):
    (project / "tcal.toml").write_text('[defaults]\ntire = "fits.json"\nsurface = "clay"\n')
    vals = config_values(project / "log.blf", tire=None, surface=None)
    assert vals["surface"] == "clay" and vals["tire"] == str(project / "fits.json")
    # a --tire flag brings its own --surface (or none): the tcal.toml's qualifies the tcal.toml's tire only
    assert config_values(project / "log.blf", tire="other.tir", surface=None)["surface"] is None
    assert config_values(project / "log.blf", tire=None, surface="gravel")["surface"] == "gravel"


def test_surface_without_a_tire_is_refused(project):
    (project / "tcal.toml").write_text('[defaults]\nsurface = "clay"\n')
    with pytest.raises(TcalError, match="no tire is set"):
        config_values(project / "log.blf", tire=None, surface=None)


def test_config_flags_a_multi_surface_tire_without_surface(project, capsys):
    (project / "tcal.toml").write_text('[defaults]\ntire = "fits.json"\n')
    code, out, _ = run_cli(["config", str(project / "log.blf"), "--json"], capsys)
    d = json.loads(out)
    assert code == 2 and "several surfaces" in d["settings"]["tire"]["problem"]
    (project / "tcal.toml").write_text('[defaults]\ntire = "fits.json"\nsurface = "clay"\n')
    code, out, _ = run_cli(["config", str(project / "log.blf"), "--json"], capsys)
    d = json.loads(out)
    assert d["settings"]["tire"]["problem"] is None and d["settings"]["surface"]["value"] == "clay"
    (project / "tcal.toml").write_text('[defaults]\ntire = "fits.json"\nsurface = "sand"\n')
    code, out, _ = run_cli(["config", str(project / "log.blf"), "--json"], capsys)
    assert code == 2 and "sand" in json.loads(out)["settings"]["tire"]["problem"]


def test_config_lists_the_machine_files_warnings(project, capsys):
    (project / "m.toml").write_text("[pile]\nstiffness = 1.0\n")
    code, out, _ = run_cli(["config", str(project / "log.blf"), "--machine", str(project / "m.toml"), "--json"],
                           capsys)
    d = json.loads(out)["settings"]["machine"]
    assert code == 0 and d["problem"] is None
    assert d["warnings"] and any("[pile] stiffness" in w for w in d["warnings"])
