"""How live ``fakefur view`` is, measured in a real page (headless Chromium).

The Figure 4 scene at 320x160 (or ``--scene``: the close-up, whose coat has the fur
layer, or benchmarks/scenes/cow.xml and cow_layer.xml, a third-party mesh; ``--res``
another film), ``llvm_ad_rgb``. The viewer runs as the command a
user starts; Playwright drives Debian's Chromium as a user would (mouse on the
slider, drag on the picture). Measured:

- first frame: from starting ``fakefur view`` to the first frame on the page
  (imports, scene load, kernel compilation, page load), with Dr.Jit's kernel cache
  empty (a fresh ``HOME``) and with it warm;
- slider: from the slider's input event to the first frame on screen that shows
  the change (page clock), while the viewer is accumulating; median and 90th
  percentile of ``--changes`` moves;
- orbit: frames on screen per second during a steady drag.

Each is printed beside its target and as a ratio to the bare render of one
1-spp frame of that film in this process (the floor the viewer adds to), rendered as the
viewer renders it (a frozen function: ``fakefur_mi.viewer.frame_function``); the
same frame traced by ``mi.render`` each time, as the viewer did before it froze its
render, is printed beside it.

    .venv/bin/python benchmarks/view.py [--scene scenes/dachshund_closeup.xml] [--res 320x240]
        [--changes N] [--drag-seconds S]
"""

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from common import ROOT, machine, set_up, write_report

SCENE = os.path.join(ROOT, 'scenes', 'dachshund_fig4.xml')
RES = (320, 160)


def bare_frame_ms(mi, path, frozen, n=30):
    """The median time of a 1-spp frame (RES) of ``path`` with its numpy copy:
    ``frozen``, as the viewer renders it, else traced by mi.render each time."""
    import drjit as dr
    import fakefur_mi
    from fakefur_mi.scene import set_resolution
    from fakefur_mi.viewer import frame_function
    scene = fakefur_mi.load_file(path)  # the fur layer grown where a coat has "shell"
    set_resolution(scene, RES)
    render = frame_function(mi) if frozen else \
        (lambda scene, seed: mi.render(scene, spp=1, seed=seed))
    times = []
    for i in range(n + 3):
        t = time.perf_counter()
        img = render(scene, i + 1)
        dr.eval(img)
        _ = img.numpy()
        times.append(1000 * (time.perf_counter() - t))
    return statistics.median(times[3:])


def start(scene, home=None, out=None):
    env = dict(os.environ, PYTHONPATH=ROOT)
    if home is not None:
        env['HOME'] = home  # Dr.Jit keeps its kernel cache in ~/.drjit
    t0 = time.time()
    proc = subprocess.Popen([sys.executable, '-m', 'fakefur_mi.cli', 'view', scene,
                             '--no-browser', '--res', f'{RES[0]}x{RES[1]}', '--spp', '100000',
                             '--variant', 'llvm_ad_rgb', '-o', out],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=env)
    url = re.match(r'fakefur view: (\S+)', proc.stdout.readline()).group(1)
    return proc, url, t0


def first_frame_s(browser, scene, home, out):
    proc, url, t0 = start(scene, home, out)
    try:
        page = browser.new_page()
        page.goto(url)
        deadline = time.time() + 120
        while time.time() < deadline:
            epoch = page.locator('#spp').inner_text()
            if epoch != '0':
                break
            time.sleep(0.005)
        shown = time.time()
        page.close()
        return shown - t0
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--scene', default=SCENE, help='the scene (default: Figure 4)')
    ap.add_argument('--changes', type=int, default=30)
    ap.add_argument('--drag-seconds', type=float, default=4.0)
    ap.add_argument('--res', default='320x160', help='the film, WxH (default 320x160)')
    args = ap.parse_args()
    global RES
    RES = tuple(int(x) for x in args.res.lower().split('x'))
    if not os.path.isfile(args.scene):
        ap.error(f'--scene: no file "{args.scene}"')
    from playwright.sync_api import sync_playwright
    mi = set_up('llvm_ad_rgb')
    chromium = shutil.which('chromium')
    out = tempfile.mkdtemp(prefix='fakefur-view-bench-')
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=['--no-sandbox'])
        cold_home = tempfile.mkdtemp(prefix='fakefur-view-home-')
        cold = first_frame_s(browser, args.scene, cold_home, out)
        warm = statistics.median(first_frame_s(browser, args.scene, cold_home, out)
                                 for _ in range(3))
        shutil.rmtree(cold_home, ignore_errors=True)

        proc, url, _ = start(args.scene, out=out)
        try:
            context = browser.new_context(bypass_csp=True,
                                          viewport={'width': 1200, 'height': 800})
            page = context.new_page()
            page.goto(url)
            page.wait_for_function('() => window.fakefur && window.fakefur.stats.frames > 10',
                                   timeout=60000)
            # slider: click along the (first) coat's density slider, alternating ends of its
            # middle
            slider = page.locator('[data-control$=".bsdf.density"]').first.bounding_box()
            latencies = []
            for k in range(args.changes):
                x = slider['x'] + slider['width'] * (0.35 if k % 2 else 0.65)
                page.mouse.click(x, slider['y'] + slider['height'] / 2)
                seq = page.evaluate('() => window.fakefur.seq')
                page.wait_for_function('s => { const h = window.fakefur.stats.header; '
                                       'return h && h.seq >= s; }', arg=seq, timeout=30000)
                latencies.append(page.evaluate(
                    's => { const st = window.fakefur.stats; '
                    'const f = st.shown.find(x => x.seq >= s); return f.t - st.sent[s]; }',
                    seq))
                page.wait_for_timeout(150)   # let it accumulate a few frames
            # orbit: a steady drag, a mouse move every ~16 ms
            canvas = page.locator('#view').bounding_box()
            cx, cy = canvas['x'] + canvas['width'] / 2, canvas['y'] + canvas['height'] / 2
            page.mouse.move(cx, cy)
            page.mouse.down()
            n0 = page.evaluate('() => window.fakefur.stats.frames')
            t0 = time.perf_counter()
            k = 0
            while time.perf_counter() - t0 < args.drag_seconds:
                k += 1
                page.mouse.move(cx + 60 * ((k // 30) % 2 * 2 - 1) * (k % 30) / 30, cy)
                page.wait_for_timeout(16)
            n1 = page.evaluate('() => window.fakefur.stats.frames')
            fps = (n1 - n0) / (time.perf_counter() - t0)
            page.mouse.up()
            context.close()
        finally:
            proc.terminate()
            proc.wait(timeout=30)
        browser.close()
    shutil.rmtree(out, ignore_errors=True)
    bare = bare_frame_ms(mi, args.scene, frozen=True)
    traced = bare_frame_ms(mi, args.scene, frozen=False)
    lat = sorted(latencies)
    med, p90 = statistics.median(lat), lat[int(0.9 * (len(lat) - 1))]
    name = os.path.basename(args.scene)
    lines = [f'# fakefur view, live in a real page: {name}', '',
             f'Machine: {machine()}. Generated by `benchmarks/view.py --scene {name}`: '
             'headless Debian Chromium driven by Playwright, the viewer as the `fakefur view` '
             f'command, {RES[0]}x{RES[1]}. Bare 1-spp frame (frozen, as the viewer renders '
             f'it, + numpy, this process): {bare:.1f} ms (median of 30); traced by mi.render '
             f'each time: {traced:.1f} ms ({traced / bare:.1f}x).', '',
             '| measure | measured | target | / bare frame |', '|---|---|---|---|',
             f'| first frame, empty kernel cache | {cold:.2f} s | < 5 s | '
             f'{1000 * cold / bare:.0f}x |',
             f'| first frame, warm kernel cache (median of 3) | {warm:.2f} s | < 5 s | '
             f'{1000 * warm / bare:.0f}x |',
             f'| slider to frame on screen, median of {len(lat)} | {med:.0f} ms | < 150 ms | '
             f'{med / bare:.1f}x |',
             f'| slider to frame on screen, 90th percentile | {p90:.0f} ms | < 150 ms | '
             f'{p90 / bare:.1f}x |',
             f'| orbit, frames on screen per second | {fps:.1f} | >= 10 | '
             f'{fps * bare / 1000:.2f} of the bare frame rate |']
    write_report(f'view_{os.path.splitext(name)[0]}.md', lines)

if __name__ == '__main__':
    main()
