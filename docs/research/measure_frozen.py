#!/usr/bin/env python3
"""Frozen frames vs. still cameras vs. motion under lossy codecs.

Builds synthetic 640x480 30 fps clips (a frozen run planted in moving footage; a still camera
with sensor noise), encodes them with the ffmpeg CLI (one thread each), decodes them back and
computes the per-frame difference metrics of curate/src/vision/metrics.rs on the <=96x72 metric
plane: `diff_mad` (mean absolute luma difference to the previous frame, grey levels 0..255) and
`exact_repeat` (the plane equals the previous one bit for bit). It also re-implements the
`FrozenFrames` rule (curate/src/vision/rules.rs) with its defaults to report what it would find.

Metric plane: the decoder output is read as full-range luma (`-pix_fmt gray`, which swscale
expands from the stream's limited range like the RGB24 path the code uses) and area-averaged to
96x72 with the spans of `box_resize` (decode.rs), rounded to u8. `--codepath` instead lets ffmpeg
scale with swscale BILINEAR to RGB24 at the plane size (what `media::video` does) and applies the
code's integer BT.601 luma.

Usage: measure_frozen.py WORKDIR [--only PREFIX[,PREFIX...]] [--codepath]
       measure_frozen.py --tables WORKDIR/results.json   (the Markdown tables)
Writes WORKDIR/results.json (per-clip segment statistics) and WORKDIR/<clip>.npz (per-frame
metrics).
"""

import json
import os
import subprocess
import sys
import time

import numpy as np

W, H, FPS, NFRAMES = 640, 480, 30, 600
PW, PH = 96, 72
FREEZE_AT = 150
REAL = "tests/fixtures/third_party/lerobot_v21_g1/videos/chunk-000/observation.images.cam_high/episode_000004.mp4"

ENCODINGS = {
    # name: ffmpeg output options
    "x264_crf0": "-c:v libx264 -preset medium -crf 0 -pix_fmt yuv420p",
    "x264_crf23_g250": "-c:v libx264 -preset medium -crf 23 -g 250 -pix_fmt yuv420p",
    "x264_crf28_g250": "-c:v libx264 -preset medium -crf 28 -g 250 -pix_fmt yuv420p",
    "svtav1_g2_crf30": "-c:v libsvtav1 -g 2 -crf 30 -pix_fmt yuv420p",
    "x264_crf18_g250": "-c:v libx264 -preset medium -crf 18 -g 250 -pix_fmt yuv420p",
    # the project's own writer (media::video EncodeConfig: preset veryfast, CRF 23, gop = fps)
    "x264_crf23_g30_veryfast": "-c:v libx264 -preset veryfast -crf 23 -g 30 -pix_fmt yuv420p",
}


# ---------------------------------------------------------------- sources

def ffmpeg_frames(args, w, h, pix="rgb24"):
    """Frames from an ffmpeg command (rawvideo on stdout)."""
    ch = 3 if pix == "rgb24" else 1
    size = w * h * ch
    p = subprocess.Popen(["ffmpeg", "-v", "error", "-threads", "1"] + args
                         + ["-f", "rawvideo", "-pix_fmt", pix, "-"],
                         stdout=subprocess.PIPE)
    while True:
        b = p.stdout.read(size)
        if len(b) < size:
            break
        a = np.frombuffer(b, np.uint8)
        yield a.reshape(h, w, ch) if ch == 3 else a.reshape(h, w)
    p.wait()


_cache = {}


def still_image(key):
    """Static textures: a mandelbrot render (for the pan) and frames of the real robot video."""
    if key in _cache:
        return _cache[key]
    if key == "mandel":
        img = next(ffmpeg_frames(["-f", "lavfi", "-i",
                                  "mandelbrot=s=1280x960:start_scale=1.5:end_pts=1:rate=30",
                                  "-frames:v", "1"], 1280, 960))
    elif key.startswith("real"):
        idx = int(key[4:])
        img = next(ffmpeg_frames(["-i", REAL, "-vf", f"select=eq(n\\,{idx})", "-frames:v", "1"],
                                 W, H))
    _cache[key] = img.astype(np.float32)
    return _cache[key]


def shift_bilinear(img, dx, dy):
    """img translated by a sub-pixel (dx, dy) (edge pixels repeated)."""
    h, w = img.shape[:2]
    ix, fx = int(np.floor(dx)), dx - np.floor(dx)
    iy, fy = int(np.floor(dy)), dy - np.floor(dy)
    ys = np.clip(np.arange(h) - iy, 0, h - 1)
    xs = np.clip(np.arange(w) - ix, 0, w - 1)
    ys1, xs1 = np.clip(ys - 1, 0, h - 1), np.clip(xs - 1, 0, w - 1)
    a = img[ys][:, xs]
    b = img[ys][:, xs1]
    c = img[ys1][:, xs]
    d = img[ys1][:, xs1]
    return (a * (1 - fx) * (1 - fy) + b * fx * (1 - fy) + c * (1 - fx) * fy + d * fx * fy)


def scene_frame(scene, t):
    """Frame t (float32 RGB) of a scene.

    arm:   fixed camera; a real robot frame as background, a 200x160 textured patch (cut from
           another real frame) moving on a sinusoid (amplitude 180 px, period 4 s: peak speed
           9.4 px/frame, slowing to 0 at the turnarounds), sub-pixel rendered.
    pan:   a slow camera pan over a mandelbrot render, 1.0 px/frame right, 0.4 px/frame down
           (0.15 px/frame on the metric plane).
    still: the real robot frame, static.
    """
    if scene == "arm":
        bg = still_image("real0").copy()
        patch_src = still_image("real200")
        x = 220 + 180 * np.sin(2 * np.pi * t / (4 * FPS))
        y = 200 + 60 * np.sin(2 * np.pi * t / (6 * FPS))
        # the patch, sub-pixel shifted, pasted at the integer part
        xi, yi = int(np.floor(x)), int(np.floor(y))
        patch = patch_src[100:300, 200:400]  # 200 x 200 region
        patch = shift_bilinear(patch, x - xi, y - yi)[:160, :200]
        bg[yi:yi + 160, xi:xi + 200] = patch
        return bg
    if scene == "pan":
        m = still_image("mandel")
        x, y = 1.0 * t, 0.4 * t
        xi, yi = int(np.floor(x)), int(np.floor(y))
        crop = m[yi:yi + H + 2, xi:xi + W + 2]
        return shift_bilinear(crop, -(x - xi), -(y - yi))[1:H + 1, 1:W + 1]
    if scene == "still":
        return still_image("real0")
    raise ValueError(scene)


def source(scene, freeze_n, sigma, seed=1):
    """The uint8 RGB frames of a clip: frames FREEZE_AT .. FREEZE_AT+freeze_n-1 all show source
    frame FREEZE_AT (a frozen camera; the clip resumes at the true time afterwards). Gaussian
    grey noise N(0, sigma) (same on R, G, B, so luma noise is sigma) is added to every frame,
    frozen ones included, independently per frame."""
    rng = np.random.default_rng(seed)
    for i in range(NFRAMES):
        t = FREEZE_AT if FREEZE_AT <= i < FREEZE_AT + freeze_n else i
        f = scene_frame(scene, t)
        if sigma > 0:
            f = f + rng.normal(0, sigma, (H, W, 1)).astype(np.float32)
        yield np.clip(np.rint(f), 0, 255).astype(np.uint8)


def real_source(freeze_n):
    """The real AV1 robot clip decoded, with frames 100 .. 100+freeze_n-1 replaced by frame 100."""
    frames = list(ffmpeg_frames(["-i", REAL], W, H))
    for i, f in enumerate(frames):
        yield frames[100] if 100 <= i < 100 + freeze_n else f


def encode(frames, opts, out):
    cmd = (["ffmpeg", "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
            "-s", f"{W}x{H}", "-r", str(FPS), "-i", "-", "-threads", "1"]
           + opts.split() + [out])
    if "libsvtav1" in opts:
        # SVT-AV1 ignores -threads; limit its thread pool (the flag is lp in 1.x)
        cmd[-1:-1] = ["-svtav1-params", "lp=1"]
    p = subprocess.Popen(cmd, stdin=subprocess.PIPE)
    for f in frames:
        p.stdin.write(f.tobytes())
    p.stdin.close()
    if p.wait() != 0:
        raise RuntimeError(" ".join(cmd))
    return " ".join(cmd)


# ---------------------------------------------------------------- metrics

def spans(s, d):
    """Starts of the box_resize footprints (decode.rs): a = o*s/d, b = max((o+1)*s/d, a+1)."""
    return np.array([o * s // d for o in range(d)])


def plane_frames(path, codepath=False):
    """The metric planes (uint8, PH x PW) of a video, decoded with ffmpeg."""
    if codepath:
        for rgb in ffmpeg_frames(["-i", path, "-vf", f"scale={PW}:{PH}:flags=bilinear"],
                                 PW, PH, "rgb24"):
            r, g, b = (rgb[..., k].astype(np.uint16) for k in range(3))
            yield ((77 * r + 150 * g + 29 * b + 128) >> 8).astype(np.uint8)
        return
    ys, xs = spans(H, PH), spans(W, PW)
    ny = np.diff(np.append(ys, H))
    nx = np.diff(np.append(xs, W))
    cnt = np.outer(ny, nx).astype(np.float64)
    for g in ffmpeg_frames(["-i", path], W, H, "gray"):
        s = np.add.reduceat(np.add.reduceat(g.astype(np.float64), ys, axis=0), xs, axis=1)
        yield np.floor(s / cnt + 0.5).astype(np.uint8)


def metrics(path, codepath=False, lag=8, back=4):
    """Per frame: diff_mad (to the previous plane), exact_repeat (equal to the previous plane),
    exact_back (equal to any of the `back` previous planes: a GOP-2 or B-frame stream repeats a
    frozen picture two or four frames apart, not one), and mad_lag (to the plane `lag` frames
    back: motion accumulates over a lag, coding and sensor noise do not)."""
    planes = [p.astype(np.int16) for p in plane_frames(path, codepath)]
    n = len(planes)
    mad = np.full(n, np.nan)
    exact = np.zeros(n, bool)
    exact_back = np.zeros(n, bool)
    madk = np.full(n, np.nan)
    for i in range(1, n):
        d = np.abs(planes[i] - planes[i - 1])
        mad[i] = d.mean()
        exact[i] = not d.any()
        exact_back[i] = any(np.array_equal(planes[i], planes[i - j])
                            for j in range(1, min(back, i) + 1))
        if i >= lag:
            madk[i] = np.abs(planes[i] - planes[i - lag]).mean()
    return mad, exact, exact_back, madk


def frozen_rule(mad, exact, core_max=0.02, min_run=8, min_exact=0.25, extend_max=0.1,
                max_bridge=2, require_exact=True):
    """FrozenFrames of rules.rs with its defaults; require_exact=False is the 'visually static'
    variant the cross-check uses. Returns a per-frame bool mask."""
    n = len(mad)
    m = np.where(np.isnan(mad), np.inf, mad)
    m[0] = np.inf
    flags = m <= core_max
    cores = []
    i = 0
    while i < n:
        if not flags[i]:
            i += 1
            continue
        s = i
        while i < n and flags[i]:
            i += 1
        if i - s >= min_run and (not require_exact or exact[s:i].sum() >= min_exact * (i - s)):
            cores.append([s, i])
    joined = []
    for r in cores:
        if joined and r[0] - joined[-1][1] <= max_bridge:
            joined[-1][1] = r[1]
        else:
            joined.append(r)
    out = np.zeros(n, bool)
    for s, e in joined:
        while s > 1 and m[s - 1] <= extend_max:
            s -= 1
        while e < n and m[e] <= extend_max:
            e += 1
        out[max(s - 1, 0):e] = True
    return out


def stats(x):
    x = x[~np.isnan(x)]
    if len(x) == 0:
        return None
    q = np.percentile(x, [1, 10, 50, 90, 99])
    return {"n": int(len(x)), "min": float(x.min()), "p1": float(q[0]), "p10": float(q[1]),
            "median": float(q[2]), "p90": float(q[3]), "p99": float(q[4]), "max": float(x.max())}


def segments(n, freeze_start, freeze_n, still):
    """Masks of the frames compared within a frozen run, within still footage, and over moving
    footage (the comparisons across a run's two edges are left out of both)."""
    idx = np.arange(n)
    frozen = (idx > freeze_start) & (idx < freeze_start + freeze_n) if freeze_n else idx < 0
    edge = (idx == freeze_start) | (idx == freeze_start + freeze_n) if freeze_n else idx < 0
    valid = idx > 0
    if still:
        return {"still": valid, "frozen": idx < 0, "moving": idx < 0}
    return {"frozen": frozen & valid, "moving": valid & ~frozen & ~edge, "still": idx < 0}


def analyse(name, path, freeze_start, freeze_n, still, codepath, work):
    mad, exact, exact_back, madk = metrics(path, codepath)
    n = len(mad)
    seg = segments(n, freeze_start, freeze_n, still)
    det = frozen_rule(mad, exact)
    det_static = frozen_rule(mad, exact, require_exact=False)
    det_back = frozen_rule(mad, exact_back)
    res = {"clip": name, "frames": n, "bytes": os.path.getsize(path)}
    for k, msk in seg.items():
        if not msk.any():
            continue
        res[k] = {"mad": stats(mad[msk]), "mad_lag8": stats(madk[msk]),
                  "exact_frac": float(exact[msk].mean()),
                  "exact_back_frac": float(exact_back[msk].mean()),
                  "frozen_rule_frac": float(det[msk].mean()),
                  "static_rule_frac": float(det_static[msk].mean()),
                  "frozen_back_rule_frac": float(det_back[msk].mean())}
    np.savez_compressed(os.path.join(work, name + (".codepath" if codepath else "") + ".npz"),
                        mad=mad, exact=exact, exact_back=exact_back, madk=madk, det=det,
                        det_static=det_static, det_back=det_back)
    return res


# ---------------------------------------------------------------- clips

def clips():
    """(name, frames-factory, encoding options, freeze_start, freeze_n, still)."""
    out = []
    for scene, ns in (("arm", (30, 100, 350)), ("pan", (100,))):
        for n in ns:
            for enc in ("x264_crf0", "x264_crf23_g250", "x264_crf28_g250", "svtav1_g2_crf30",
                        "x264_crf23_g30_veryfast"):
                out.append((f"{scene}_N{n}_{enc}", (scene, n, 0), ENCODINGS[enc], n, False))
            for sig in (2, 4):
                out.append((f"{scene}_N{n}_x264_crf18_g250_sigma{sig}", (scene, n, sig),
                            ENCODINGS["x264_crf18_g250"], n, False))
            out.append((f"{scene}_N{n}_svtav1_g2_crf30_sigma2", (scene, n, 2),
                        ENCODINGS["svtav1_g2_crf30"], n, False))
    for sig in (1, 2, 4):
        for enc in ("x264_crf0", "x264_crf23_g250", "x264_crf28_g250", "svtav1_g2_crf30",
                    "x264_crf18_g250"):
            out.append((f"still_sigma{sig}_{enc}", ("still", 0, sig), ENCODINGS[enc], 0, True))
    for n in (30, 100):
        for enc in ("x264_crf23_g250", "svtav1_g2_crf30"):
            out.append((f"real_N{n}_{enc}", ("real", n, 0), ENCODINGS[enc], n, False))
    return out


def main():
    work = sys.argv[1]
    only = sys.argv[sys.argv.index("--only") + 1] if "--only" in sys.argv else ""
    codepath = "--codepath" in sys.argv
    os.makedirs(work, exist_ok=True)
    rpath = os.path.join(work, "results_codepath.json" if codepath else "results.json")
    results = json.load(open(rpath)) if os.path.exists(rpath) else {}
    commands = {}
    # the real clip itself, as LeRobot wrote it
    if not only or "real" in only:
        r = analyse("real_original", REAL, 0, 0, False, codepath, work)
        results["real_original"] = r
    for name, (scene, n, sig), opts, freeze_n, still in clips():
        if only and not any(name.startswith(o) for o in only.split(",")):
            continue
        out = os.path.join(work, name + (".mkv" if "svtav1" in opts else ".mp4"))
        t0 = time.time()
        if not os.path.exists(out):
            frames = real_source(n) if scene == "real" else source(scene, n, sig)
            commands[name] = encode(frames, opts, out)
        fs = 100 if scene == "real" else FREEZE_AT
        results[name] = analyse(name, out, fs, freeze_n, still, codepath, work)
        results[name]["encode_opts"] = opts
        print(f"{name}: {time.time() - t0:.1f}s", json.dumps(
            {k: (v["mad"]["median"], v["exact_frac"]) for k, v in results[name].items()
             if isinstance(v, dict) and "mad" in v}), flush=True)
        json.dump(results, open(rpath, "w"), indent=1)
    if commands:
        cpath = os.path.join(work, "commands.json")
        old = json.load(open(cpath)) if os.path.exists(cpath) else {}
        old.update(commands)
        json.dump(old, open(cpath, "w"), indent=1)


if __name__ == "__main__" and "--tables" not in sys.argv:
    main()


# ---------------------------------------------------------------- report tables

def fmt(x, nd=3):
    if x is None:
        return "–"
    if x == 0:
        return "0"
    if abs(x) < 0.001:
        return f"{x:.1e}"
    return f"{x:.{nd}f}" if abs(x) < 10 else f"{x:.1f}"


def tables(rpath):
    """Markdown tables of a results.json (python measure_frozen.py --tables results.json)."""
    r = json.load(open(rpath))
    print("| clip | frozen diff_mad median / p90 / p99 / max | exact | moving p1 / p10 / median"
          " | moving med ÷ frozen med | moving p1 ÷ frozen p99 | exact ≤4 back | FrozenFrames"
          " recall | with ≤4-back repeats | static recall | moving flagged |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for k, v in r.items():
        if "frozen" not in v:
            continue
        f, m = v["frozen"]["mad"], v["moving"]["mad"]
        ratio = m["median"] / f["median"] if f["median"] > 0 else float("inf")
        margin = m["p1"] / f["p99"] if f["p99"] > 0 else float("inf")
        print(f"| {k} | {fmt(f['median'])} / {fmt(f['p90'])} / {fmt(f['p99'])} / {fmt(f['max'])}"
              f" | {v['frozen']['exact_frac']:.2f} | {fmt(m['p1'])} / {fmt(m['p10'])} /"
              f" {fmt(m['median'])} | {fmt(ratio, 1) if ratio != float('inf') else '∞'} |"
              f" {fmt(margin, 2) if margin != float('inf') else '∞'} |"
              f" {v['frozen'].get('exact_back_frac', float('nan')):.2f} |"
              f" {v['frozen']['frozen_rule_frac']:.2f} |"
              f" {v['frozen'].get('frozen_back_rule_frac', float('nan')):.2f} |"
              f" {v['frozen']['static_rule_frac']:.2f} |"
              f" {max(v['moving']['frozen_rule_frac'], v['moving']['static_rule_frac']):.3f} |")
    print()
    print("| clip | still diff_mad median / p90 / p99 / max | min | exact | exact ≤4 back |"
          " FrozenFrames flagged | with ≤4-back repeats | static flagged |")
    print("|---|---|---|---|---|---|---|---|")
    for k, v in r.items():
        if "still" not in v:
            continue
        s = v["still"]["mad"]
        print(f"| {k} | {fmt(s['median'])} / {fmt(s['p90'])} / {fmt(s['p99'])} / {fmt(s['max'])}"
              f" | {fmt(s['min'])} | {v['still']['exact_frac']:.2f} |"
              f" {v['still'].get('exact_back_frac', float('nan')):.2f} |"
              f" {v['still']['frozen_rule_frac']:.2f} |"
              f" {v['still'].get('frozen_back_rule_frac', float('nan')):.2f} |"
              f" {v['still']['static_rule_frac']:.2f} |")
    print()
    print("| clip | lag-8 MAD: frozen median / p99 | still median / p99 |"
          " moving p1 / p10 / median | moving p1 ÷ frozen p99 |")
    print("|---|---|---|---|---|")
    work = os.path.dirname(rpath)
    for k, v in r.items():
        z = os.path.join(work, k + ".npz")
        if not os.path.exists(z):
            continue
        madk = np.load(z)["madk"]
        n = len(madk)
        idx = np.arange(n)
        fs = 0 if k.startswith("still") or k == "real_original" else (
            100 if k.startswith("real") else FREEZE_AT)
        fn = 0 if fs == 0 else int(k.split("_N")[1].split("_")[0])
        # leave out the lags that reach across a run's edge
        near = np.zeros(n, bool)
        for e in ((fs, fs + fn) if fn else ()):
            near |= (idx >= e) & (idx < e + 8)
        fro = (idx >= fs) & (idx < fs + fn) & ~near
        mov = ~fro & ~near & ~np.isnan(madk)
        if k.startswith("still"):
            st, fro, mov = stats(madk[mov]), None, None
        else:
            st = None
            fro = stats(madk[fro]) if fro.any() else None
            mov = stats(madk[mov])
        g = lambda x, q: fmt(x[q]) if x else "–"
        marg = (mov["p1"] / fro["p99"] if fro["p99"] > 0 else float("inf")) if fro and mov else None
        print(f"| {k} | {g(fro, 'median')} / {g(fro, 'p99')} | {g(st, 'median')} / {g(st, 'p99')}"
              f" | {g(mov, 'p1')} / {g(mov, 'p10')} / {g(mov, 'median')} |"
              f" {'–' if marg is None else ('∞' if marg == float('inf') else fmt(marg, 1))} |")


if __name__ == "__main__" and "--tables" in sys.argv:
    tables(sys.argv[sys.argv.index("--tables") + 1])
