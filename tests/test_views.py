"""What an engineer looks at, on real LIGGGHTS: the ParaView files (read back with VTK's own
XML readers), the collapse movie, `strawcal status` on a running campaign, and the report
page rendered in headless Chromium (Debian `chromium`, which `.ci/run` installs)."""

import json
import os
import shutil
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from click.testing import CliRunner
from strawcal_cli.main import main

from strawcal.config import load_config
from strawcal.simulate import prepare_run, simulate

ROOT = Path(__file__).resolve().parents[1]
PARTICLE = {"material.straw.density_mode": "particle"}


def _needed(what: str, found):
    """A tool these tests need: in CI (CI=true) its absence fails the test, never skips it."""
    if not found:
        if os.environ.get("CI") == "true":
            pytest.fail(f"{what} is missing on the CI machine; .ci/run must install it")
        pytest.skip(f"{what} is not installed")
    return found


@pytest.fixture
def vtk_xml():
    try:
        from vtkmodules.vtkIOXML import vtkXMLPolyDataReader
    except ImportError:
        vtkXMLPolyDataReader = None
    return _needed("the vtk package (pip install vtk)", vtkXMLPolyDataReader)


@pytest.fixture
def chromium():
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        _needed("playwright (pip install playwright)", None)
    return _needed("Debian chromium (apt-get install chromium)",
                   shutil.which("chromium") or shutil.which("chromium-browser"))


def _read(reader_cls, path: Path):
    r = reader_cls()
    r.SetFileName(str(path))
    r.Update()
    return r.GetOutput()


def test_a_run_opens_in_paraview_as_one_series_and_has_a_movie(liggghts, vtk_xml, tmp_path):
    cfg = load_config(overrides={**PARTICLE, "fidelity.tiny.vtk": "series"})
    r = simulate(cfg, {}, seed=5, fidelity="tiny", out_dir=tmp_path / "series")
    assert r.status == "ok", r.reason
    m = r.media
    assert m["pvd"] == "post/repose.pvd" and m["movie"] == "collapse.webp" and "error" not in m
    post = tmp_path / "series" / "post"
    sets = [(float(d.get("timestep")), d.get("part"), d.get("file"))
            for d in ET.parse(post / "repose.pvd").iter("DataSet")]
    times = sorted({t for t, _, _ in sets})
    assert len(times) == m["vtk_frames"] >= 5
    assert all({p for t2, p, _ in sets if t2 == t} == {"0", "1"} for t in times)  # both parts each time
    cyl_z = []
    for t, part, f in sets:
        data = _read(vtk_xml, post / f)
        if part == "0":  # the spheres, with the straw each belongs to
            assert data.GetNumberOfPoints() == r.n_particles > 100
            names = {data.GetPointData().GetArrayName(i) for i in range(data.GetPointData().GetNumberOfArrays())}
            assert {"id", "id_multisphere", "radius", "v", "mass"} <= names
        else:
            cyl_z.append((t, data.GetNumberOfPoints(), data.GetBounds()[4] if data.GetNumberOfPoints() else None))
    lifting = [z for _, n, z in sorted(cyl_z) if n]
    assert len(lifting) >= 3 and lifting[0] == pytest.approx(0.0005, abs=1e-6)  # tube.stl sits 0.5 mm up
    assert all(b > a for a, b in zip(lifting, lifting[1:], strict=False))  # the cylinder rises
    assert sorted(cyl_z)[-1][1] == 0  # and is gone at the end
    # the movie: as many frames as dumps, playable; its frames are removed once it is made
    import cv2
    cap = cv2.VideoCapture(str(tmp_path / "series" / "collapse.mp4"))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == m["movie_frames"] >= 10
    ok, anim = cv2.imreadanimation(str(tmp_path / "series" / "collapse.webp"))
    assert ok and len(anim.frames) == n
    assert not (tmp_path / "series" / "frames").exists()
    # output options change neither the physics nor the run's id
    off = load_config(overrides={**PARTICLE, "fidelity.tiny.vtk": "off", "fidelity.tiny.movie": False})
    r2 = simulate(off, {}, seed=5, fidelity="tiny", out_dir=tmp_path / "off")
    assert r2.angle_deg == r.angle_deg and r2.media == {}
    assert not (tmp_path / "off" / "post").exists() and not (tmp_path / "off" / "collapse.webp").exists()
    assert prepare_run(cfg, {}, 5, "tiny")[1] == prepare_run(off, {}, 5, "tiny")[1] == r.run_id


def _status(name: str, cwd: Path) -> dict:
    out = subprocess.run([sys.executable, "-m", "strawcal_cli.main", "status", "--name", name, "--json"],
                         cwd=cwd, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_status_of_a_running_campaign_and_its_report_in_a_browser(liggghts, chromium, tmp_path, monkeypatch,
                                                                 paper):
    from playwright.sync_api import sync_playwright

    sets = ["--set", 'material.straw.density_mode="particle"', "--set", "parameters.jkr_surface_energy.high=0.11"]
    camp = subprocess.Popen([sys.executable, "-m", "strawcal_cli.main", "run-pb", "--fidelity", "tiny",
                             "--name", "web", "--jobs", "2", "--quiet", *sets], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen = None
    deadline = time.time() + 240
    while camp.poll() is None and time.time() < deadline:
        if (tmp_path / "runs/web/progress.json").is_file():
            st = _status("web", tmp_path)
            j = st["journal"] or {}
            if st["running"] and j.get("label") == "PB" and 0 < j.get("done", 0) < j.get("total", 0):
                seen = st
                break
        time.sleep(0.3)
    out, _ = camp.communicate(timeout=300)
    assert camp.returncode == 0, out
    assert seen is not None, "status never saw the campaign running its PB batch"
    assert seen["holder"] == camp.pid  # the lock's holder, read without taking it
    assert {s["name"]: s["state"] for s in seen["stages"]}["pb"] == "running"
    assert seen["journal"]["total"] == 12 and seen["journal"]["latest"]
    after = _status("web", tmp_path)
    assert not after["running"] and after["finished"].get("ok", 0) + after["finished"].get("standing", 0) == 12
    assert {s["name"]: s["state"] for s in after["stages"]}["pb"] == "done" and not after["unfinished"]

    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(main, ["ccd", "--responses", str(paper / "table10_ccd.csv"), "--factors", "C,E,G",
                                  "--out", "ccd", *sets])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["verify", "--from", "ccd", "--fidelity", "tiny", "--seeds", "3",
                                  "--name", "web", "--quiet", *sets])
    assert r.exit_code in (0, 3), r.output
    assert (tmp_path / "runs/web/verify/contact_sheet.png").is_file()
    assert (tmp_path / "runs/web/pb/contact_sheet.png").is_file()
    r = CliRunner().invoke(main, ["report", "--name", "web", *sets])
    assert r.exit_code == 0, r.output
    # every link is relative: the page works from a copy of the campaign folder
    copy = tmp_path / "elsewhere" / "web"
    shutil.copytree(tmp_path / "runs/web", copy)
    shutil.rmtree(tmp_path / "runs/web")
    problems: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-dev-shm-usage"])
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        page.on("console", lambda msg: problems.append(f"console {msg.type}: {msg.text}")
                if msg.type in ("error", "warning") else None)
        page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
        page.on("requestfailed", lambda req: problems.append(f"failed to load {req.url}: {req.failure}"))
        page.goto((copy / "report" / "report.html").as_uri())
        page.wait_for_load_state("load")
        images = page.evaluate("Array.from(document.images).map(i => [i.getAttribute('src'), i.complete,"
                               " i.naturalWidth])")
        headings = page.evaluate("Array.from(document.querySelectorAll('h2')).map(h => h.textContent)")
        key = page.inner_text("section.result p.key")
        links = page.evaluate("Array.from(document.querySelectorAll('a[href$=\".pvd\"]')).map(a => a.href)")
        artifacts = Path(os.environ.get("STRAWCAL_TEST_ARTIFACTS", ROOT / "test-artifacts"))
        artifacts.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(artifacts / "report.png"), full_page=True)
        browser.close()
    assert not problems, problems
    srcs = [s for s, _, _ in images]
    assert all(done and width > 0 for _, done, width in images), images
    assert "../verify/contact_sheet.png" in srcs and "../pb/contact_sheet.png" in srcs
    assert any(s.endswith("/collapse.webp") for s in srcs)  # the movie plays in the page
    assert headings[0] == "Result" and key.split(": ", 2)[1].split(":")[0] in ("VERIFIED", "CONSISTENT", "REJECTED")
    assert len(links) == 3 and all(Path(link.removeprefix("file://")).is_file() for link in links)
    assert (artifacts / "report.png").stat().st_size > 10_000
