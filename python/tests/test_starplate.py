"""Tests of the Python module against the CLI it must equal, and against independent tools
(astropy's WCS, the CLI's own files). Run by `bash scripts/test.sh` (pytest in target/pyvenv);
the GPU tests use STARPLATE_TEST_BACKEND (vulkan on lavapipe in CI), and with CI=true a missing
adapter fails them."""

import csv
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import starplate

REPO = Path(__file__).resolve().parents[2]
BACKEND = os.environ.get("STARPLATE_TEST_BACKEND", "auto")


def cli_path() -> Path:
    p = Path(os.environ.get("STARPLATE_BIN", REPO / "target" / "release" / "starplate"))
    if not p.exists():
        pytest.fail(f"the CLI {p} is missing: build it with `cargo build --release` "
                    "(scripts/test.sh does) or set STARPLATE_BIN")
    return p


def cli(*args, cwd=None) -> subprocess.CompletedProcess:
    r = subprocess.run([str(cli_path()), *map(str, args)], capture_output=True, text=True,
                       cwd=cwd, env={**os.environ, "STARPLATE_BACKEND": BACKEND})
    assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def renderer(tmp_path_factory):
    cache = tmp_path_factory.mktemp("atlas-cache")
    return starplate.Renderer(BACKEND, atlas_cache=cache)


def small_sky(side=512, **extra):
    """The default scene (Orion's belt through the rig) on a smaller detector whose pixels
    keep the field: the pitch grows with the side shrinking."""
    changes = {"frame.width_px": side, "frame.height_px": side,
               "sensor.pixel_pitch_um": 5.5 * 2048 / side}
    changes.update(extra)
    return starplate.Config.default().replace(changes)


def read_rss_kib() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS")


def test_a_frame_from_python_equals_the_clis_byte_for_byte(renderer, tmp_path):
    cfg = small_sky()
    f = renderer.render(cfg, frame=0)
    assert f.image.dtype == np.uint16 and f.image.shape == (512, 512)
    assert f.expected.dtype == np.float32 and f.expected.shape == (512, 512)
    toml = tmp_path / "scene.toml"
    toml.write_text(cfg.to_toml())
    cli("render", "--config", toml, "--out", tmp_path / "cli", "--frames", 1,
        "--atlas-cache", "off")
    written = f.write(tmp_path / "py")
    assert [Path(p).name for p in written] == ["frame_0000.fits", "frame_0000.png",
                                               "frame_0000_expected.exr", "frame_0000_truth.csv",
                                               "frame_0000_truth.json"]
    for name in ["frame_0000.fits", "frame_0000.png", "frame_0000_truth.csv",
                 "frame_0000_truth.json"]:
        a = (tmp_path / "py" / name).read_bytes()
        b = (tmp_path / "cli" / name).read_bytes()
        assert a == b, f"{name} differs between Python and the CLI"
    # The exr crate writes an EXR's blocks in any order (threads): compared by its pixels.
    for d in ("py", "cli"):
        exr, _ = starplate.read_frame(tmp_path / d / "frame_0000_expected.exr")
        assert exr.dtype == np.float32 and np.array_equal(exr, f.expected), d
    png, _ = starplate.read_frame(tmp_path / "cli" / "frame_0000.png")
    assert np.array_equal(png, f.image)
    # The in-memory arrays are what the files hold.
    from astropy.io import fits
    with fits.open(tmp_path / "cli" / "frame_0000.fits") as hdul:
        data = hdul[0].data
        assert np.array_equal(data.astype(np.uint16), f.image)
        # The file's cards hold 15 significant digits; `header` keeps the full double.
        for k in ("EXPTIME", "GAIN", "SATURATE", "CRVAL1", "CD2_2", "A_3_0", "MJD-OBS"):
            assert hdul[0].header[k] == pytest.approx(f.header[k], rel=1e-14), k
        for k in ("DATE-OBS", "CTYPE1", "SEED", "ADAPTER"):
            assert hdul[0].header[k] == f.header[k], k
        # Every card of the file is in `header`, but for what the FITS layer adds: EXTEND and
        # its COMMENTs (cfitsio), EXTNAME '_PRIMARY' (the fitsio crate).
        file_keys = [k for k in hdul[0].header.keys()
                     if k not in ("EXTEND", "COMMENT", "EXTNAME")]
        assert sorted(file_keys) == sorted(f.header), set(file_keys) ^ set(f.header)
        for k in file_keys:
            v = hdul[0].header[k]
            assert v == (pytest.approx(f.header[k], rel=1e-14)
                         if isinstance(v, float) else f.header[k]), k
    # Self-test: another seed gives another frame, so the equality above can fail.
    other = renderer.render(cfg.replace({"render.seed": 43}), frame=0)
    assert not np.array_equal(other.image, f.image)


def test_the_truth_columns_are_the_truth_csvs(renderer, tmp_path):
    f = renderer.render(small_sky(), frame=0)
    f.write(tmp_path, formats=[])
    with open(tmp_path / "frame_0000_truth.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(f.truth.keys()) == list(rows[0].keys())
    assert len(rows) == len(f.truth["id"]) > 5
    for i, r in enumerate(rows):
        assert int(r["id"]) == f.truth["id"][i]
        assert float(r["x_px"]) == f.truth["x_px"][i]
        assert r["placement"] == f.truth["placement"][i]
        assert float(r["ra_deg"]) == f.truth["ra_deg"][i]
    assert np.all(f.truth["epoch_jyear"] == 2026.9)
    assert f.truth["x_px"].dtype == np.float64 and f.truth["id"].dtype == np.int64


def test_injected_errors_are_in_the_truth_columns(renderer):
    cfg = small_sky(256, **{"inject.missing_probability": 0.5, "inject.false_stars": 3})
    t = renderer.render(cfg, frame=0).truth
    kinds = set(t["injected"])
    assert {"missing", "false"} <= kinds, kinds
    assert t["rendered_x_px"].dtype == np.float64
    assert np.isnan(t["rendered_x_px"]).sum() < len(t["id"])


def test_astropys_wcs_puts_the_truth_stars_on_their_pixels(renderer):
    from astropy.wcs import WCS
    cfg = small_sky()
    f = renderer.render(cfg, frame=0)
    w = WCS(f.wcs_header())
    assert w.sip is not None  # the default collimator distorts: RA---TAN-SIP
    t = f.truth
    x, y = w.all_world2pix(t["ra_deg"], t["dec_deg"], 0)  # origin 0: starplate's pixels
    err = np.hypot(x - t["x_px"], y - t["y_px"])
    assert err.max() < 1e-3, err.max()
    # The header states the epoch of those positions.
    assert f.header["MJD-OBS"] == pytest.approx(51544.5 + (2026.9 - 2000.0) * 365.25)
    assert f.header["DATE-OBS"].startswith("2026-11-")
    # Must-fail: the catalogue epoch's positions (J1991.25) miss by the proper motion, and a
    # swapped axis misses by far more.
    plate = starplate.plate(ra_deg=84.0, dec_deg=-1.0, mag_limit=6.5)
    by_hip = {p["hip"]: p for p in plate["pinholes"]}
    moved = [i for i, h in enumerate(t["hip"]) if h in by_hip]
    assert moved
    ra0 = np.array([by_hip[t["hip"][i]]["ra_deg"] for i in moved])
    dec0 = np.array([by_hip[t["hip"][i]]["dec_deg"] for i in moved])
    x0, y0 = w.all_world2pix(ra0, dec0, 0)
    miss = np.hypot(x0 - t["x_px"][moved], y0 - t["y_px"][moved])
    assert miss.max() > 10 * err.max()
    xs, ys = w.all_world2pix(t["ra_deg"], t["dec_deg"], 0)
    assert np.hypot(ys - t["x_px"], xs - t["y_px"]).max() > 1.0


def test_centroid_of_an_array_equals_the_cli_on_the_same_fits(renderer, tmp_path):
    f = renderer.render(small_sky(), frame=0)
    f.write(tmp_path, formats=["fits"])
    r = cli("centroid", tmp_path / "frame_0000.fits", "--method", "gauss", "--json",
            "--truth", tmp_path / "frame_0000_truth.csv")
    want = json.loads(r.stdout)
    got = starplate.centroid(f.image, method="gauss", gain=f.header["GAIN"],
                             saturation=f.header["SATURATE"], truth=f)
    assert len(got) == len(want["stars"]) > 5
    for g, w in zip(got, want["stars"]):
        for k in ("x", "y", "flux", "snr", "sigma_x_px", "flags"):
            assert g[k] == w[k], k
    assert got.match == want["match"]
    assert got.noise_adu == want["noise_adu"]
    # Other dtypes are accepted. Integers in 0..65535 are ADU, measured as the uint16 image;
    # floats as floats (as the CLI measures a float FITS): float64 and float32 copies agree.
    # Floats lose the 1-ADU quantum the noise estimator corrects for (here 1.45 against
    # 1.52 ADU), which reweights the fit's pixels: the centroids move by less than each star's
    # own 1-sigma error (0.6 sigma at most on this frame).
    kw = dict(method="gauss", gain=f.header["GAIN"], saturation=f.header["SATURATE"])
    as_i32 = starplate.centroid(f.image.astype(np.int32), **kw)
    assert np.array_equal(as_i32["x"], got["x"])
    as_f64 = starplate.centroid(f.image.astype(np.float64), **kw)
    as_f32 = starplate.centroid(f.image.astype(np.float32), **kw)
    assert np.array_equal(as_f64["x"], as_f32["x"])
    assert np.all(np.abs(as_f64["x"] - got["x"]) < got["sigma_x_px"])
    assert type(got["x"]) is np.ndarray  # a column is a plain array
    # A structured array of the truth's columns (no placement: the frame's bounds decide)
    # scores the same.
    rec = np.rec.fromarrays([f.truth["id"], f.truth["x_px"], f.truth["y_px"]],
                            names="id,x_px,y_px")
    assert starplate.centroid(f.image, **kw, truth=rec).match == got.match
    # The match is real: a truth shifted by 3 px (beyond the 2-px gate) matches almost nothing
    # (a star may land near another one).
    shifted = dict(f.truth)
    shifted["x_px"] = f.truth["x_px"] + 3.0
    assert starplate.centroid(f.image, truth=shifted).match["matched"] <= 0.2 * len(got)


def test_bad_input_raises_value_error_naming_the_key():
    cfg = starplate.Config.default()
    with pytest.raises(ValueError, match=r"detector\.gain_e_per_adu.*out of range"):
        cfg.replace({"detector.gain_e_per_adu": -1.0})
    with pytest.raises(ValueError, match=r"ra_dgs.*did you mean `ra_deg`"):
        cfg.replace({"pointing.ra_dgs": 1.0})
    with pytest.raises(ValueError, match=r"frame\.width_px"):
        cfg.replace({"frame.width_px": "wide"})
    with pytest.raises(ValueError, match=r"`frame\.width_px` is a value"):
        cfg.replace({"frame.width_px.x": 1})
    with pytest.raises(ValueError, match=r"backend"):
        starplate.Renderer("metal")
    with pytest.raises(ValueError, match=r"2-D"):
        starplate.centroid(np.zeros(16))
    with pytest.raises(ValueError, match=r"method"):
        starplate.centroid(np.zeros((16, 16), np.uint16), method="best")
    with pytest.raises(FileNotFoundError, match=r"no-such\.toml"):
        starplate.Config.from_toml(Path("no-such.toml"))
    with pytest.raises(ValueError, match=r"line 1|:1:"):
        starplate.Config.from_toml("[frame\nwidth_px = 2\n")
    # A valid replacement keeps everything else and the comments.
    c = cfg.replace({"pointing.ra_deg": 10.0, "frame.width_px": 512})
    assert c["pointing.ra_deg"] == 10.0 and c["frame.width_px"] == 512
    assert c["pointing.dec_deg"] == cfg["pointing.dec_deg"]
    assert "# " in c.to_toml()
    assert starplate.Config.from_toml(c.to_toml())["frame.width_px"] == 512


def test_validate_warns_about_tables_the_scene_ignores():
    c = starplate.Config.from_toml("[scene]\nkind = \"random\"\n[pointing]\nra_deg = 10.0\n")
    warnings = c.validate()
    assert any("[pointing]" in w for w in warnings), warnings
    assert starplate.Config.default().validate() == []
    # The code's default scene is the sky, as the default file says.
    assert starplate.Config.from_toml("[pointing]\nra_deg = 84.0\n")["scene.kind"] == "sky"
    assert starplate.Config.from_toml("")["frame.width_px"] == 2048  # all defaults


def test_two_hundred_renders_keep_memory_flat(renderer):
    cfg = starplate.Config.from_toml(
        "[frame]\nwidth_px = 256\nheight_px = 256\n[scene]\nkind = \"random\"\nstar_count = 20\n")
    for i in range(20):
        renderer.render(cfg, frame=i)
    before = read_rss_kib()
    for i in range(200):
        f = renderer.render(cfg, frame=i)
        assert f.image.shape == (256, 256)
    grown_mib = (read_rss_kib() - before) / 1024
    # Keeping every frame would hold 200 x 256 x 256 x (2 + 4) B = 75 MiB.
    assert grown_mib < 16, f"RSS grew by {grown_mib:.1f} MiB over 200 renders"


def test_another_thread_runs_while_a_frame_renders(renderer):
    cfg = starplate.Config.from_toml(
        "[frame]\nwidth_px = 2048\nheight_px = 2048\n[scene]\nkind = \"random\"\n"
        "star_count = 1000\n")
    renderer.render(cfg)  # warm: the pipelines and the scene
    ticks = [0]
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks[0] += 1

    t = threading.Thread(target=count)
    t.start()
    time.sleep(0.05)
    t0, k0 = time.perf_counter(), ticks[0]
    renderer.render(cfg, frame=1)
    t1, k1 = time.perf_counter(), ticks[0]
    stop.set()
    t.join()
    # With the GIL held through the render, the counter would stand still (it gets the GIL
    # back only at Python's 5-ms switch interval *between* bytecodes of this thread).
    assert t1 - t0 > 0.02
    assert k1 - k0 > 10_000, f"{k1 - k0} ticks in {t1 - t0:.3f} s"


def test_render_views_draws_the_three_views_from_one_truth(renderer):
    views = renderer.render_views(small_sky(), frame=0)
    assert set(views) == {"star-sensor", "autocollimator", "x-ccd"}
    ac = views["autocollimator"]
    assert ac.view == "autocollimator" and ac.image.dtype == np.uint16
    assert ac.wcs_header() == {} and views["star-sensor"].wcs_header() != {}
    rot = views["x-ccd"].view_truth["rotations"]
    assert rot == views["star-sensor"].view_truth["rotations"]


def test_gpu_errors_are_gpu_error_not_an_abort(tmp_path):
    code = ("import starplate\n"
            "try:\n    starplate.Renderer('vulkan')\n"
            "except starplate.GpuError as e:\n    print('GpuError', e)\n")
    env = {**os.environ, "VK_ICD_FILENAMES": str(tmp_path / "none.json")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("GpuError no GPU adapter found for backend `vulkan`"), r.stdout
    assert issubclass(starplate.GpuError, RuntimeError)


def test_plate_and_optics_report_are_the_clis_json(tmp_path):
    p = starplate.plate(ra_deg=84.0, dec_deg=-1.0, mag_limit=6.5, out=tmp_path / "plate.csv")
    cli("plate", "--ra", 84, "--dec", -1, "--mag-limit", 6.5, "--out", tmp_path / "cli.csv")
    assert (tmp_path / "plate.csv").read_bytes() == (tmp_path / "cli.csv").read_bytes()
    assert len(p["pinholes"]) > 10 and p["ra_deg"] == pytest.approx(84.0)
    with pytest.raises(ValueError, match="--dec"):
        starplate.plate(dec_deg=95.0)
    cfg = starplate.Config.default()
    r = starplate.optics_report(cfg)
    toml = tmp_path / "d.toml"
    toml.write_text(cfg.to_toml())
    want = json.loads(cli("optics", "report", "--config", toml, "--out", tmp_path / "o",
                          "--json").stdout)
    assert r == want


def test_batch_shards_from_python_equal_one_cli_run(tmp_path):
    job = starplate.Config.from_toml(
        "[frame]\nwidth_px = 128\nheight_px = 128\n[scene]\nkind = \"random\"\n"
        "star_count = 10\n[batch]\nframes = 6\n")
    seen = []
    for i in range(2):
        rep = starplate.batch(job, tmp_path / "py", shard=(i, 2), backend=BACKEND,
                              atlas_cache="off", progress=lambda d, t: seen.append((d, t)))
        assert rep["rendered"] == 3
    assert seen[-1] == (3, 3)
    assert starplate.batch_merge(tmp_path / "py", 6) == (6, [])
    (tmp_path / "job.toml").write_text(job.to_toml())
    cli("batch", tmp_path / "job.toml", "--out", tmp_path / "cli", "--atlas-cache", "off")
    cli("batch", "merge", tmp_path / "cli")

    def sums(d):
        out = {}
        for line in (d / "manifest.jsonl").read_text().splitlines():
            e = json.loads(line)
            out[e["frame"]] = sorted((f["path"], f["sha256"]) for f in e["files"])
        return out

    assert sums(tmp_path / "py") == sums(tmp_path / "cli")
    # An exception in the progress callback reaches the caller.
    with pytest.raises(ZeroDivisionError):
        starplate.batch(job, tmp_path / "again", backend=BACKEND, atlas_cache="off",
                        progress=lambda d, t: 1 / 0)


def test_campaign_returns_the_clis_report_shape(renderer):
    cfg = starplate.Config.default()
    rep = starplate.campaign(cfg, [-20.0, 40.0], frames_per_temp=1, renderer=renderer)
    assert {"rates", "temperatures", "adapter", "elapsed_s"} <= set(rep)
    assert len(rep["temperatures"]) == 2
    with pytest.raises(ValueError, match="frames_per_temp"):
        starplate.campaign(cfg, [-20.0, 40.0], frames_per_temp=0)


def test_budget_from_python_is_the_clis_and_shards_merge(tmp_path, renderer):
    cfg = starplate.Config.from_toml("[frame]\nwidth_px = 1024\nheight_px = 1024\n")
    toml = tmp_path / "b.toml"
    toml.write_text(cfg.to_toml())
    want = json.loads(cli("budget", "--config", toml, "--temps", "0:40:20", "--trials", 2,
                          "--sensitivity-trials", 0, "--out", tmp_path / "cli",
                          "--json").stdout)
    for i in range(2):
        part = starplate.budget(cfg, tmp_path / "py", trials=2, sensitivity_trials=0,
                                temps="0:40:20", shard=(i, 2), renderer=renderer)
        assert part["trials"] == 1
    got = starplate.budget_merge([tmp_path / "py"], trials=2)
    for rep in (got, want):
        rep.pop("elapsed_s")
    assert got == want and got["trials"] == 2 and len(got["rates"]) == 12
    with pytest.raises(ValueError, match="--shard"):
        starplate.budget(cfg, tmp_path / "bad", shard=(2, 2))
    with pytest.raises(ValueError, match="trials"):
        starplate.budget(cfg, tmp_path / "bad", trials=0)
    with pytest.raises(ValueError, match="trial 2 of"):
        starplate.budget_merge([tmp_path / "py"], trials=3)


def test_truth_frame_is_a_pandas_frame_when_pandas_is_there(renderer):
    pd = pytest.importorskip("pandas")
    f = renderer.render(small_sky(256), frame=0)
    df = f.truth_frame()
    assert isinstance(df, pd.DataFrame) and list(df.columns) == list(f.truth)


def test_the_monte_carlo_example_runs_and_its_sigmas_are_honest(tmp_path):
    script = REPO / "examples" / "monte_carlo.py"
    r = subprocess.run([sys.executable, str(script), "--frames", "12", "--side", "512",
                        "--backend", BACKEND, "--out", str(tmp_path)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "12 frames in" in r.stdout
    line = next(l for l in r.stdout.splitlines() if l.startswith("isolated"))
    sx = float(line.split("std(dx/sigma_x) ")[1].split(",")[0])
    # Isolated stars' errors match their reported sigmas (a few hundred stars: +-15 %).
    assert 0.8 < sx < 1.2, r.stdout
