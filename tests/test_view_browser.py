"""``fakefur view`` in a real browser: Debian's Chromium, headless, driven by
Playwright (its ``executable_path``; Playwright's own browser download is not
used). The server runs as the ``fakefur view`` command, as a user starts it.
"""

import asyncio
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, 'scenes', 'dachshund_fig4.xml')
CHROMIUM = shutil.which('chromium') or shutil.which('chromium-browser')

pytestmark = pytest.mark.skipif(CHROMIUM is None, reason='no chromium (apt install chromium; '
                                                        'scripts/setup.sh installs it)')


def start_view(*args, out):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.Popen([sys.executable, '-m', 'fakefur_mi.cli', 'view', *args, '-o',
                             str(out), '--no-browser', '--variant', 'llvm_ad_rgb'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = proc.stdout.readline()
    m = re.match(r'fakefur view: (http://\S+)', line)
    if not m:
        proc.kill()
        raise AssertionError(f'no URL printed: {line!r} {proc.stderr.read()}')
    return proc, m.group(1)


@pytest.fixture(scope='module')
def server(tmp_path_factory):
    out = tmp_path_factory.mktemp('saved')
    proc, url = start_view(SCENE, '--res', '160x80', '--spp', '8', out=out)
    yield url, out
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)


@pytest.fixture(scope='module')
def browser():
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=['--no-sandbox'])
        yield b
        b.close()


@pytest.fixture
def page(browser, server):
    # bypass_csp lets the test read the page's counters (test_page_keeps_to_its_csp
    # checks the page itself without it)
    context = browser.new_context(bypass_csp=True, viewport={'width': 1200, 'height': 800})
    pg = context.new_page()
    errors = []
    pg.on('pageerror', lambda e: errors.append(str(e)))
    pg.goto(server[0])
    pg.wait_for_function('() => window.fakefur && window.fakefur.stats.frames > 0',
                         timeout=60000)
    yield pg
    context.close()
    assert not errors, errors


def canvas_pixels(pg):
    from PIL import Image
    return np.asarray(Image.open(io.BytesIO(pg.locator('#view').screenshot())), np.float64)


def settle(pg, seq=None):
    """Wait for the first frame that shows message ``seq`` (default: the last sent)."""
    seq = pg.evaluate('() => window.fakefur.seq') if seq is None else seq
    pg.wait_for_function('s => { const h = window.fakefur.stats.header; '
                         'return h && h.seq >= s; }', arg=seq, timeout=30000)
    return seq


def one_spp(pg):
    """Accumulate 1 spp only: the image is then the same for the same state."""
    box = pg.locator('[data-control="render.spp"]')
    box.fill('1')
    box.dispatch_event('change')
    settle(pg)


def lab_hue(srgb8):
    """CIELAB (hue in degrees, lightness L*) of an 8-bit sRGB colour."""
    import colour
    L, a, b = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(np.asarray(srgb8, np.float64)[..., :3] / 255))
    return np.degrees(np.arctan2(b, a)) % 360, L


def angle_between(a, b):
    d = abs(a - b) % 360
    return min(d, 360 - d)


def status(pg):
    return pg.locator('#status').inner_text()


def test_the_page_shows_every_control_and_streams_frames(page, server):
    ids = page.eval_on_selector_all('[data-control]', 'els => els.map(e => e.dataset.control)')
    for name in ('hair_color', 'skin_color', 'kd', 'ks', 'exponent', 'density', 'hair_area',
                 'shadow', 'hair_count', 'multiple_scattering', 'tangent_space'):
        assert f'dog.bsdf.{name}' in ids
    assert {'key.azimuth', 'key.elevation', 'key.strength', 'render.spp', 'render.width',
            'render.height'} <= set(ids)
    page.wait_for_function('() => window.fakefur.stats.header.spp >= 8', timeout=30000)
    img = canvas_pixels(page)
    assert img.std() > 10   # a picture, not a blank canvas
    assert page.locator('#spp').inner_text() == '8/8'


def test_a_slider_changes_the_image(page):
    one_spp(page)
    before = canvas_pixels(page)
    slider = page.locator('[data-control="dog.bsdf.density"]')
    box = slider.bounding_box()
    page.mouse.click(box['x'] + 3, box['y'] + box['height'] / 2)  # density near 0.01
    settle(page)
    after = canvas_pixels(page)
    assert float(page.locator('[data-control="dog.bsdf.density"]').input_value()) < 50
    assert np.abs(after - before).mean() > 3, np.abs(after - before).mean()
    # the dog's skin shows: where the image changed, its CIELAB hue moves from between
    # the fur's (sRGB 209, 146, 117: hue 51) and the skin's (255, 182, 193: hue 10) to
    # the skin's, and it gets lighter (the skin is the lighter of the two)
    changed = np.abs(after - before).sum(-1) > 10
    hue = {'before': lab_hue(before[changed].mean(0)), 'after': lab_hue(after[changed].mean(0)),
           'fur': lab_hue((209, 146, 117)), 'skin': lab_hue((255, 182, 193))}
    to_skin = {k: angle_between(hue[k][0], hue['skin'][0]) for k in ('before', 'after')}
    assert to_skin['after'] < angle_between(hue['after'][0], hue['fur'][0]), hue
    assert to_skin['after'] < to_skin['before'] - 5, hue
    assert hue['after'][1] > hue['before'][1], hue


def test_drag_orbits_shift_drag_pans_wheel_zooms(page):
    one_spp(page)
    canvas = page.locator('#view')
    box = canvas.bounding_box()
    cx, cy = box['x'] + box['width'] / 2, box['y'] + box['height'] / 2
    shots = [canvas_pixels(page)]
    for action in ('orbit', 'pan', 'zoom'):
        if action == 'zoom':
            page.mouse.move(cx, cy)
            page.mouse.wheel(0, -400)
        else:
            if action == 'pan':
                page.keyboard.down('Shift')
            page.mouse.move(cx, cy)
            page.mouse.down()
            for k in range(1, 7):
                page.mouse.move(cx + 10 * k, cy + 2 * k)
            page.mouse.up()
            if action == 'pan':
                page.keyboard.up('Shift')
        page.wait_for_timeout(100)  # the page sends a move once per animation frame
        settle(page)
        shots.append(canvas_pixels(page))
        assert np.abs(shots[-1] - shots[-2]).mean() > 2, action


def test_save_writes_a_valid_exr_and_xml(page, server):
    import mitsuba as mi
    mi.set_variant('llvm_ad_rgb')
    import fakefur_mi  # noqa: F401
    from fakefur_mi.images import read_exr
    page.locator('#save').click()
    page.wait_for_function('() => document.getElementById("status").textContent'
                           '.startsWith("saved")', timeout=30000)
    files = re.findall(r'\S+\.(?:exr|png|xml)', status(page))
    assert len(files) == 3
    out = os.path.realpath(server[1])
    for f in files:
        assert os.path.dirname(os.path.realpath(f)) == out
    img, header = read_exr(next(f for f in files if f.endswith('.exr')))
    w, h = page.evaluate('() => [window.fakefur.stats.header.width, '
                         'window.fakefur.stats.header.height]')
    assert img.shape == (h, w, 3) and np.isfinite(img).all() and img.mean() > 0.01
    scene = mi.load_file(next(f for f in files if f.endswith('.xml')))
    assert tuple(scene.sensors()[0].film().size()) == (w, h)


@pytest.mark.parametrize('raw, words', [
    ('{"type": "set", "values": {"dog.bsdf.density": NaN}}', ['"density"', 'finite']),
    ('{"type": "set", "values": {"dog.bsdf.shadow": 7}}', ['"shadow"', '[0, 1]', '7']),
    ('{"type": "set", "values": {"dog.bsdf.colour": "#ffffff"}}',
     ['unknown control', 'dog.bsdf.colour']),
    ('{"type": "set", "values": {"render.width": 60000, "render.height": 60000}}',
     ['"width"', '60000']),
    ('{"type": "camera", "orbit": "left"}', ['"orbit"', 'two numbers']),
    ('{"type": "delete"}', ['unknown message type', '"delete"']),
    ('{"type": "set", "values": {"dog.bsdf.kd": 0.5}', ['JSON']),
    ('[1, 2, 3]', ['JSON object']),
])
def test_bad_values_from_a_crafted_client_are_refused_on_the_page(page, raw, words):
    page.evaluate('text => window.fakefur.sendRaw(text)', raw)
    page.wait_for_function('() => document.getElementById("status").className === "error"',
                           timeout=10000)
    text = status(page)
    for w in words:
        assert w in text, text
    # nothing crashed: a good change still renders
    page.locator('[data-control="dog.bsdf.kd"]').focus()
    page.keyboard.press('ArrowLeft')
    settle(page)


def test_save_takes_no_path_from_the_page(page, server):
    before = set(os.listdir(server[1]))
    page.evaluate('() => window.fakefur.sendRaw(JSON.stringify({type: "save", '
                  'path: "../../escaped.xml", files: ["/tmp/escaped.exr"]}))')
    page.wait_for_function('() => document.getElementById("status").textContent'
                           '.startsWith("saved")', timeout=30000)
    new = set(os.listdir(server[1])) - before
    assert len(new) == 3 and not any('escaped' in n for n in new)
    assert not os.path.exists(os.path.join(os.path.dirname(str(server[1])), 'escaped.xml'))


def test_the_page_keeps_to_its_csp(browser, server):
    """Without bypassing the page's Content-Security-Policy, it still runs (its script
    and style carry the nonce)."""
    context = browser.new_context()
    pg = context.new_page()
    errors = []
    pg.on('console', lambda m: errors.append(m.text) if m.type == 'error' else None)
    pg.goto(server[0])
    pg.wait_for_selector('[data-control="dog.bsdf.density"]', timeout=30000)
    deadline = time.time() + 30
    while pg.locator('#spp').inner_text() == '0' and time.time() < deadline:
        time.sleep(0.1)
    assert pg.locator('#spp').inner_text() != '0'
    context.close()
    assert not [e for e in errors if 'Content Security Policy' in e], errors


def run_async(coro):
    """asyncio.run on a thread of its own (Playwright's sync API holds this one's loop)."""
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, coro).result()


def http_status(url, headers=None):
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {})) as r:
            return r.status, dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers)


def test_the_token_origin_and_host_are_checked(server):
    url = server[0]
    base, token = url.split('?token=')
    assert base.startswith('http://127.0.0.1:')  # bound to the loopback by default
    code, headers = http_status(url)
    assert code == 200 and "script-src 'nonce-" in headers['Content-Security-Policy']
    assert http_status(base)[0] == 403
    wrong = token[:-1] + ('y' if token[-1] != 'y' else 'z')  # one character off
    assert http_status(base + '?token=' + wrong)[0] == 403
    assert http_status(url, {'Origin': 'http://evil.example'})[0] == 403
    assert http_status(url, {'Host': 'evil.example'})[0] == 403

    async def socket(headers, query):
        import aiohttp
        ws_url = base.replace('http://', 'ws://') + 'ws?token=' + query
        async with aiohttp.ClientSession() as s:
            try:
                async with s.ws_connect(ws_url, headers=headers) as ws:
                    msg = await ws.receive(timeout=10)
                    return json.loads(msg.data)['type']
            except aiohttp.WSServerHandshakeError as e:
                return e.status

    assert run_async(socket({'Origin': 'http://evil.example'}, token)) == 403
    assert run_async(socket({}, 'wrong')) == 403
    assert run_async(socket({'Origin': base.rstrip('/')}, token)) == 'controls'


def test_a_client_that_does_not_acknowledge_gets_no_queue(server):
    """Only the newest frame is sent, and only once the last one was acknowledged:
    a client that never acknowledges gets one frame however many are rendered."""
    import aiohttp
    base, token = server[0].split('?token=')

    async def run():
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(base.replace('http://', 'ws://') + 'ws?token=' + token) as ws:
                frames = []
                await ws.send_str(json.dumps({'type': 'set', 'seq': 1,
                                              'values': {'render.spp': 400}}))
                end = time.time() + 3
                while time.time() < end:
                    try:
                        m = await ws.receive(timeout=end - time.time())
                    except asyncio.TimeoutError:
                        break
                    if m.type == aiohttp.WSMsgType.BINARY:
                        n = int.from_bytes(m.data[:4], 'little')
                        frames.append(json.loads(m.data[4:4 + n]))
                first = list(frames)
                await ws.send_str(json.dumps({'type': 'ack', 'frame': first[-1]['id']}))
                while True:
                    m = await ws.receive(timeout=10)
                    if m.type == aiohttp.WSMsgType.BINARY:
                        n = int.from_bytes(m.data[:4], 'little')
                        return first, json.loads(m.data[4:4 + n])

    first, after = run_async(run())
    assert len(first) == 1
    assert after['id'] > first[0]['id'] + 5   # the newest: the frames between were dropped


def test_ctrl_c_stops_it_cleanly(tmp_path):
    proc, url = start_view(SCENE, '--res', '64x32', '--spp', '4', out=tmp_path)
    assert http_status(url)[0] == 200
    proc.send_signal(signal.SIGINT)
    rc = proc.wait(timeout=30)
    err = proc.stderr.read()
    assert rc == 0, err
    assert 'fakefur view: stopped' in err and 'Traceback' not in err
    assert os.listdir(tmp_path) == []
