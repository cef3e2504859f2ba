"""A render from Python against `starplate bench render` on the same frame, interleaved.

    python python/bench/render.py [--width 2048] [--height 2048] [--stars 1000] [--frames 20]
                                  [--backend vulkan] [--rounds 3] [--bin target/release/starplate]

The frame is `bench render`'s: the code's default configuration with a random scene of
`--stars` stars. `bench render` reports the median of its frames' stage timings (star pass,
detector pass, readback, on the device's clock as the renderer measures them); here the median
wall time of `Renderer.render(cfg, frame=k, expected=False)` is measured around the call, so it
also holds what Python adds: the call, the frame's per-frame scene steps (motion, injection),
the truth table and the numpy arrays (the image's vector becomes the array: no copy). Rounds
alternate the two, and the ratio is taken within each round (the machine's speed drifts).
"""

import argparse
import json
import statistics
import subprocess
import time

import starplate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--width", type=int, default=2048)
    ap.add_argument("--height", type=int, default=2048)
    ap.add_argument("--stars", type=int, default=1000)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--backend", default="vulkan")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--bin", default="target/release/starplate")
    a = ap.parse_args()
    cfg = starplate.Config.from_toml(
        f"[frame]\nwidth_px = {a.width}\nheight_px = {a.height}\n"
        f"[scene]\nkind = \"random\"\nstar_count = {a.stars}\n")
    r = starplate.Renderer(a.backend, atlas_cache="off")
    r.render(cfg, frame=0, expected=False)  # warm: pipelines, the scene
    rows = []
    for k in range(a.rounds):
        out = subprocess.run([a.bin, "bench", "render", "--width", str(a.width), "--height",
                              str(a.height), "--stars", str(a.stars), "--frames", str(a.frames),
                              "--backend", a.backend, "--json"],
                             capture_output=True, text=True, check=True)
        bench_ms = json.loads(out.stdout)["total_ms"]
        times = []
        for f in range(1, a.frames + 1):
            t0 = time.perf_counter()
            frame = r.render(cfg, frame=f, expected=False)
            times.append((time.perf_counter() - t0) * 1e3)
            assert frame.image.shape == (a.height, a.width)
        py_ms = statistics.median(times)
        rows.append((bench_ms, py_ms))
        print(f"round {k}: bench render {bench_ms:.2f} ms, Python {py_ms:.2f} ms "
              f"({py_ms / bench_ms:.3f}x)")
    ratios = [p / b for b, p in rows]
    print(json.dumps({"adapter": r.adapter, "width": a.width, "height": a.height,
                      "stars": a.stars, "frames": a.frames,
                      "bench_render_ms": [b for b, _ in rows], "python_ms": [p for _, p in rows],
                      "ratio_median": statistics.median(ratios)}))


if __name__ == "__main__":
    main()
