import os
import shutil
import stat
from pathlib import Path

import pytest

from strawcal.config import load_config

PAPER = Path(__file__).resolve().parents[1] / "src" / "strawcal" / "data" / "paper"


# The paper stand-in (strawcal.standin) and the test backends built on it are the paper's own
# response surface, in Table 5's natural units; the embedded default widens G beyond Table 5
# (see wheat_straw.toml), so tests of the stand-in use Table 5's range.
TABLE5 = {"parameters.jkr_surface_energy.high": 0.11}


@pytest.fixture
def config():
    """The embedded default with Table 5's range of G."""
    return load_config(overrides=TABLE5)


@pytest.fixture
def paper():
    return PAPER


@pytest.fixture
def liggghts():
    """The real binary. In CI (CI=true) its absence fails the test instead of skipping it."""
    path = shutil.which("liggghts")
    if path is None:
        if os.environ.get("CI") == "true":
            pytest.fail("liggghts is not installed on the CI machine; .ci/run must install it")
        pytest.skip("liggghts not installed (apt-get install -y liggghts)")
    return path


@pytest.fixture
def fake_liggghts(tmp_path, monkeypatch):
    """Install a fake `liggghts` script with the given shell body and point strawcal at it."""
    def make(body: str) -> Path:
        script = tmp_path / "bin" / "liggghts"
        script.parent.mkdir(exist_ok=True)
        script.write_text("#!/bin/sh\n" + body + "\n")
        script.chmod(script.stat().st_mode | stat.S_IEXEC)
        monkeypatch.setenv("STRAWCAL_LIGGGHTS", str(script))
        return script
    return make
