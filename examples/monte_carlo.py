"""A user's first hour with starplate from Python: a Monte Carlo of centroid accuracy.

100 frames of the real sky at random attitudes, rendered in memory through the rig's source
chain and collimator, centroided by the Gaussian fit, and scored against the truth: the
position errors' rms per axis, their spread against the centroider's own 1-sigma estimates
(for isolated stars, and for those with a neighbour within 8 px, which blend), and a histogram
with matplotlib when it is installed.

    pip install ./python            # once, from the repository root
    python examples/monte_carlo.py [--frames 100] [--side 1024] [--backend auto] [--out DIR]

Each frame's attitude is uniform on the sphere (a normalised 4-D Gaussian quaternion, Shoemake,
"Uniform random rotations", Graphics Gems III, 1992), so the star count per frame varies with
the galactic latitude; frames with fewer than two catalogue stars above the limit are kept and
simply contribute no pairs.
"""

import argparse
import os
import time

import numpy as np

import starplate


def random_quaternion(rng: np.random.Generator) -> list:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return [float(v) for v in (q if q[0] >= 0 else -q)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--side", type=int, default=1024, help="detector side, px")
    ap.add_argument("--backend", default="auto", help="auto | vulkan | gl | cpu")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", default="monte_carlo", help="folder for the histogram")
    a = ap.parse_args()

    rng = np.random.default_rng(a.seed)
    # The default rig (Orion's belt scene's sensor) on a smaller detector of the same field:
    # the pixel pitch grows as the side shrinks.
    base = starplate.Config.default().replace({
        "frame.width_px": a.side,
        "frame.height_px": a.side,
        "sensor.pixel_pitch_um": 5.5 * 2048 / a.side,
    })
    r = starplate.Renderer(a.backend)
    print(f"renderer: {r.adapter} [{r.backend}]")

    dx, dy, sx, sy, snr, near = [], [], [], [], [], []
    found = truth_total = 0
    t0 = time.perf_counter()
    for k in range(a.frames):
        cfg = base.replace({"pointing.quaternion": random_quaternion(rng),
                            "render.seed": a.seed + k})
        f = r.render(cfg, frame=0)
        stars = starplate.centroid(f.image, method="gauss", gain=f.header["GAIN"],
                                   saturation=f.header["SATURATE"], truth=f)
        m = stars.match
        found += m["matched"]
        truth_total += m["truth_count"]
        # Pair each detection with its nearest truth star inside the 2-px gate.
        t = f.truth
        inside = t["placement"] != "outside"
        tx, ty = t["x_px"][inside], t["y_px"][inside]
        for s in stars:
            if not len(tx):
                break
            d = np.hypot(tx - s["x"], ty - s["y"])
            i = int(np.argmin(d))
            if d[i] < 2.0:
                dx.append(s["x"] - tx[i])
                dy.append(s["y"] - ty[i])
                sx.append(s["sigma_x_px"])
                sy.append(s["sigma_y_px"])
                snr.append(s["snr"])
                # The distance to the next truth star: close pairs blend.
                others = np.hypot(tx - tx[i], ty - ty[i])
                others[i] = np.inf
                near.append(others.min() if len(others) > 1 else np.inf)
    elapsed = time.perf_counter() - t0
    dx, dy, sx, sy, snr, near = map(np.asarray, (dx, dy, sx, sy, snr, near))
    print(f"{a.frames} frames in {elapsed:.1f} s ({a.frames / elapsed:.1f} frames/s), "
          f"{found} of {truth_total} truth stars found")
    if len(dx):
        print(f"rms error x {np.sqrt(np.mean(dx**2)):.4f} px, y {np.sqrt(np.mean(dy**2)):.4f} px; "
              f"median SNR {np.median(snr):.0f}")
        # Normalised errors: ~1 when the reported sigmas are honest. They are for isolated
        # stars; a star within 8 px of another blends with it, which its sigma does not count.
        iso = near > 8.0
        for name, m in (("isolated (next star > 8 px)", iso), ("with a neighbour <= 8 px", ~iso)):
            if m.sum() > 2:
                print(f"{name}: {m.sum()} stars, std(dx/sigma_x) {np.std(dx[m] / sx[m]):.2f}, "
                      f"std(dy/sigma_y) {np.std(dy[m] / sy[m]):.2f}")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no histogram")
        return
    os.makedirs(a.out, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4))
    bins = np.linspace(-0.2, 0.2, 81)
    ax.hist(dx, bins=bins, alpha=0.6, label="x (column)")
    ax.hist(dy, bins=bins, alpha=0.6, label="y (row)")
    ax.set_xlabel("centroid - truth [px]")
    ax.set_ylabel("stars")
    ax.set_title(f"Gaussian fit, {a.frames} random attitudes")
    ax.legend()
    path = os.path.join(a.out, "centroid_errors.png")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"histogram: {path}")


if __name__ == "__main__":
    main()
