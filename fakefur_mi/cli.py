"""The ``fakefur`` command: render scenes, turntables and the case study's figures.

    fakefur render [SCENE] [-o OUT.exr] [--spp N] [--res WxH] [--variant V]
                   [--seed S] [-D name=value ...]
    fakefur turntable [SCENE] --frames N [-o OUT.gif] [...]
    fakefur figures [-o OUT.png] [...]

SCENE is a Mitsuba XML file or a Python scene script (a ``.py`` file whose
``make_scene(**params)`` returns a dict scene); the default is the case study's
Figure 4 Dachshund. Bad input gets one line on stderr and a non-zero exit;
output files are written whole or not at all.
"""

import argparse
import contextlib
import importlib.util
import math
import os
import re
import signal
import sys
import tempfile
import threading
import time

SCENES_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'scenes')
DEFAULT_SCENE = os.path.join(SCENES_DIR, 'dachshund_fig4.xml')
FIGURES = (('fig4', 'Figure 4'), ('fig5', 'Figure 5'), ('fig6', 'Figure 6'))
FULL_COAT = 10.0  # the density of the figures' second row: a coat that hides the skin


class CLIError(Exception):
    """A problem with the user's input: printed as one line, exit status 2."""


# -- variants ------------------------------------------------------------------

def available_variants():
    import mitsuba as mi
    return list(mi.variants())


def pick_variant(requested=None):
    """The requested variant (checked), or the fastest usable: cuda, llvm, scalar."""
    import drjit as dr
    from .llvm import llvm_problem
    variants = available_variants()
    if requested is not None:
        if requested not in variants:
            raise CLIError(f'unknown variant "{requested}"; this Mitsuba has: '
                           + ', '.join(variants))
        if requested.startswith('cuda_') and not dr.has_backend(dr.JitBackend.CUDA):
            raise CLIError(f'variant "{requested}" needs a CUDA GPU, and none was found')
        if requested.startswith('llvm_') and llvm_problem():
            raise CLIError(f'variant "{requested}": {llvm_problem()}')
        return requested
    if 'cuda_ad_rgb' in variants and dr.has_backend(dr.JitBackend.CUDA):
        return 'cuda_ad_rgb'
    if 'llvm_ad_rgb' in variants and llvm_problem() is None:
        return 'llvm_ad_rgb'
    return 'scalar_rgb'


def set_variant(requested=None, quiet=False):
    import mitsuba as mi
    variant = pick_variant(requested)
    mi.set_variant(variant)
    import fakefur_mi  # noqa: F401  (registers fakefur for it)
    if not quiet:
        print(f'fakefur: using variant {variant}', file=sys.stderr)
    return variant


# -- scenes --------------------------------------------------------------------

def parse_defines(items):
    out = {}
    for item in items or []:
        m = re.fullmatch(r'([A-Za-z_][A-Za-z0-9_]*)=(.*)', item)
        if not m or m.group(2) == '':
            raise CLIError(f'bad -D "{item}": expected name=value')
        out[m.group(1)] = m.group(2)
    return out


def mitsuba_message(exc):
    """One line from a Mitsuba loading error (it may hold a plugin's traceback)."""
    text = str(exc).strip()
    last = text.splitlines()[-1] if text else type(exc).__name__
    first = text.splitlines()[0] if text else ''
    where = re.search(r'(?:At|Error while loading) (.+?\(line \d+, col \d+\))', first)
    last = re.sub(r'^\w*Error: ', '', last)
    last = re.sub(r'^\[[\w.]+:\d+\] ', '', last)
    unused = re.findall(r'\$(\w+)=', text)
    if 'unused parameters' in text and unused:
        return ('the scene declares no parameter ' + ', '.join(f'"{u}"' for u in unused)
                + ' (-D sets a <default> of the XML scene)')
    if where and where.group(1) not in last:
        return f'{where.group(1)}: {last}'
    return last


def load_scene(path, defines):
    """Load an XML scene or a Python scene script, with -D parameters."""
    import mitsuba as mi
    if not os.path.isfile(path):
        raise CLIError(f'scene file "{path}" does not exist')
    try:
        if path.endswith('.py'):
            spec = importlib.util.spec_from_file_location('fakefur_scene_script', path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            if not hasattr(module, 'make_scene'):
                raise CLIError(f'scene script "{path}" defines no make_scene(**params)')
            try:
                scene_dict = module.make_scene(**defines)
            except TypeError as e:
                raise CLIError(f'scene script "{path}": {e}')
            return mi.load_dict(scene_dict)
        return mi.load_file(path, **defines)
    except CLIError:
        raise
    except Exception as e:  # Mitsuba's parser and plugin errors
        raise CLIError(f'cannot load "{path}": {mitsuba_message(e)}')


def prepared_scene(path, defines, res, spp):
    """The scene at ``res`` (if given) and its spp: ``spp``, else the scene's own."""
    scene = load_scene(path, defines)
    if res:
        set_resolution(scene, res)
    return scene, spp or scene.sensors()[0].sampler().sample_count()


def parse_res(text):
    m = re.fullmatch(r'(\d+)[xX](\d+)', text or '')
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise CLIError(f'bad --res "{text}": expected WIDTHxHEIGHT, e.g. 640x320')
    return int(m.group(1)), int(m.group(2))


def set_resolution(scene, res):
    import mitsuba as mi
    params = mi.traverse(scene.sensors()[0])
    params['film.size'] = mi.ScalarVector2u(res)
    params['film.crop_size'] = mi.ScalarVector2u(res)
    params['film.crop_offset'] = mi.ScalarPoint2u(0, 0)
    params.update()


# -- rendering -----------------------------------------------------------------

class Progress:
    """A progress bar over sample passes, with the time spent and an ETA."""

    def __init__(self, total, label, stream=sys.stderr, width=28):
        self.total, self.label, self.stream, self.width = total, label, stream, width
        self.start = time.perf_counter()
        self.done = 0
        self.show()

    def step(self, n=1):
        self.done += n
        self.show()

    def show(self):
        elapsed = time.perf_counter() - self.start
        frac = self.done / self.total if self.total else 1.0
        bar = '#' * int(round(frac * self.width))
        eta = elapsed / self.done * (self.total - self.done) if self.done else float('nan')
        eta_text = f'ETA {eta:5.1f} s' if self.done else 'ETA   ...'
        self.stream.write(f'\r{self.label} [{bar:<{self.width}}] {self.done}/{self.total} '
                          f'{elapsed:6.1f} s  {eta_text}')
        if self.done >= self.total:
            self.stream.write('\n')
        self.stream.flush()


def render_passes(scene, spp, seed, label='render', passes=None):
    """Render spp samples per pixel in passes (one progress step each); the mean image."""
    import drjit as dr
    import mitsuba as mi
    import numpy as np
    passes = passes or min(spp, 16)
    counts = [spp // passes + (1 if i < spp % passes else 0) for i in range(passes)]
    progress = Progress(passes, label)
    acc = None
    for i, n in enumerate(counts):
        img = mi.render(scene, spp=n, seed=seed * 100003 + i)
        dr.eval(img)
        img = np.array(img, dtype=np.float64) * n
        acc = img if acc is None else acc + img
        progress.step()
    return (acc / spp).astype(np.float32)


def tonemap(img):
    """Linear RGB -> 8-bit sRGB (clipped), as a numpy array (H, W, 3)."""
    import numpy as np
    x = np.clip(img[..., :3], 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (s * 255 + 0.5).astype(np.uint8)


@contextlib.contextmanager
def atomic_outputs(paths):
    """Yield temporary paths beside ``paths``; move them into place only on success."""
    tmps = []
    try:
        for p in paths:
            d = os.path.dirname(os.path.abspath(p))
            try:
                os.makedirs(d, exist_ok=True)
                fd, tmp = tempfile.mkstemp(prefix='.fakefur-', suffix=os.path.splitext(p)[1],
                                           dir=d)
                os.close(fd)
            except OSError as e:
                raise CLIError(f'cannot write "{p}": {e.strerror or e}')
            tmps.append(tmp)
        yield tmps
        for tmp, p in zip(tmps, paths):
            os.replace(tmp, p)
        tmps = []
    finally:
        for tmp in tmps:
            with contextlib.suppress(OSError):
                os.remove(tmp)


def write_exr(path, img, meta, layers=None):
    """A linear RGB EXR with ``meta`` as fakefur_* header attributes (and extra
    RGB ``layers``, name -> image)."""
    import numpy as np
    import OpenEXR
    header = {'compression': OpenEXR.ZIP_COMPRESSION, 'type': OpenEXR.scanlineimage}
    header.update({f'fakefur_{k}': v for k, v in meta.items()})
    channels = {'RGB': np.ascontiguousarray(img[..., :3], dtype=np.float32)}
    for name, layer in (layers or {}).items():
        channels[f'{name}.RGB'] = np.ascontiguousarray(layer[..., :3], dtype=np.float32)
    OpenEXR.File(header, channels).write(path)


def read_exr(path):
    """(image (H, W, 3) float32, header dict) of an EXR written by write_exr."""
    import OpenEXR
    f = OpenEXR.File(path)
    return f.channels()['RGB'].pixels, f.header()


def write_png(path, rgb8):
    from PIL import Image
    Image.fromarray(rgb8).save(path, format='PNG')


def check_output(path, exts, what):
    if os.path.splitext(path)[1].lower() not in exts:
        raise CLIError(f'{what} "{path}" must end in ' + ' or '.join(exts))
    if os.path.isdir(path):
        raise CLIError(f'{what} "{path}" is a directory')


# -- commands ------------------------------------------------------------------

def default_output(scene_path, ext):
    stem = os.path.splitext(os.path.basename(scene_path))[0]
    return os.path.join('renders', stem + ext)


def cmd_render(args):
    defines = parse_defines(args.define)
    res = parse_res(args.res) if args.res else None
    out = args.output or default_output(args.scene, '.exr')
    check_output(out, ('.exr',), 'output')
    png = os.path.splitext(out)[0] + '.png'
    variant = set_variant(args.variant)
    scene, spp = prepared_scene(args.scene, defines, res, args.spp)
    with atomic_outputs([out, png]) as (tmp_exr, tmp_png):
        t0 = time.perf_counter()
        img = render_passes(scene, spp, args.seed)
        seconds = time.perf_counter() - t0
        write_exr(tmp_exr, img, {'scene': os.path.abspath(args.scene), 'spp': int(spp),
                                 'variant': variant, 'seed': int(args.seed),
                                 'render_time_s': float(round(seconds, 3)),
                                 'defines': ' '.join(f'{k}={v}' for k, v in defines.items())})
        write_png(tmp_png, tonemap(img))
    print(f'fakefur: {img.shape[1]}x{img.shape[0]}, {spp} spp in {seconds:.1f} s -> '
          f'{out}, {png}', file=sys.stderr)
    return 0


def orbit_target(scene):
    """The point the camera orbits: where its view ray passes the dog's centre."""
    import mitsuba as mi
    import numpy as np
    sensor = scene.sensors()[0]
    m = np.array(mi.traverse(sensor)['to_world'].matrix, dtype=np.float64).reshape(4, 4)
    origin, forward = m[:3, 3], m[:3, 2] / np.linalg.norm(m[:3, 2])
    shapes = [s for s in scene.shapes() if s.id() != 'floor'] or scene.shapes()
    lo = np.min([np.array(s.bbox().min) for s in shapes], axis=0)
    hi = np.max([np.array(s.bbox().max) for s in shapes], axis=0)
    centre = 0.5 * (lo + hi)
    return origin, origin + forward * float(np.dot(centre - origin, forward))


def cmd_turntable(args):
    import mitsuba as mi
    import numpy as np
    from PIL import Image
    if args.frames < 2:
        raise CLIError(f'--frames must be >= 2, got {args.frames}')
    defines = parse_defines(args.define)
    res = parse_res(args.res) if args.res else None
    out = args.output or default_output(args.scene, '.gif')
    check_output(out, ('.gif',), 'output')
    sheet = os.path.splitext(out)[0] + '_sheet.png'
    set_variant(args.variant)
    scene, spp = prepared_scene(args.scene, defines, res, args.spp)
    origin, target = orbit_target(scene)
    params = mi.traverse(scene.sensors()[0])
    arm = origin - target
    frames = []
    with atomic_outputs([out, sheet]) as (tmp_gif, tmp_sheet):
        progress = Progress(args.frames, 'turntable')
        for k in range(args.frames):
            a = 2 * math.pi * k / args.frames
            c, s = math.cos(a), math.sin(a)
            o = target + np.array([c * arm[0] + s * arm[2], arm[1], -s * arm[0] + c * arm[2]])
            params['to_world'] = mi.ScalarTransform4f().look_at(
                origin=[float(x) for x in o], target=[float(x) for x in target], up=[0, 1, 0])
            params.update()
            img = np.array(mi.render(scene, spp=spp, seed=args.seed * 100003 + k))
            frames.append(tonemap(img))
            progress.step()
        images = [Image.fromarray(f) for f in frames]
        images[0].save(tmp_gif, format='GIF', save_all=True, append_images=images[1:],
                       duration=int(1000 / args.fps), loop=0)
        write_png(tmp_sheet, contact_sheet(frames, cols=min(args.frames, 6)))
    print(f'fakefur: {args.frames} frames -> {out}, {sheet}', file=sys.stderr)
    return 0


def contact_sheet(frames, cols, gap=4):
    import numpy as np
    h, w = frames[0].shape[:2]
    rows = -(-len(frames) // cols)
    sheet = np.full((rows * h + (rows - 1) * gap, cols * w + (cols - 1) * gap, 3), 255, np.uint8)
    for i, f in enumerate(frames):
        r, c = divmod(i, cols)
        sheet[r * (h + gap):r * (h + gap) + h, c * (w + gap):c * (w + gap) + w] = f
    return sheet


def hstack(images, gap=6):
    import numpy as np
    sep = np.full((images[0].shape[0], gap, 3), 255, np.uint8)
    return np.concatenate(sum(([sep, im] for im in images[1:]), [images[0]]), axis=1)


def vstack(images, gap=6):
    import numpy as np
    sep = np.full((gap, images[0].shape[1], 3), 255, np.uint8)
    return np.concatenate(sum(([sep, im] for im in images[1:]), [images[0]]), axis=0)


def label_image(rgb8, lines, height=44):
    """The image with a white caption band of text lines below it."""
    import numpy as np
    from PIL import Image, ImageDraw, ImageFont
    h, w = rgb8.shape[:2]
    canvas = Image.new('RGB', (w, h + height), 'white')
    canvas.paste(Image.fromarray(rgb8), (0, 0))
    draw = ImageDraw.Draw(canvas)
    font = ImageFont.load_default(size=15)
    for i, line in enumerate(lines):
        draw.text((8, h + 4 + 19 * i), line, fill=(20, 20, 20), font=font)
    return np.array(canvas)


def cmd_figures(args):
    sys.path.insert(0, SCENES_DIR)
    import dachshund
    res = parse_res(args.res) if args.res else None
    out = args.output or os.path.join('renders', 'figures.png')
    check_output(out, ('.png',), 'output')
    set_variant(args.variant)
    rows = []
    with atomic_outputs([out]) as (tmp,):
        for density, coat in ((1.0, 'Table 1 coat: D 1.0'), (FULL_COAT, f'full coat: D {FULL_COAT:g}')):
            panels = []
            for name, title in FIGURES:
                scene, spp = prepared_scene(
                    os.path.join(SCENES_DIR, f'dachshund_{name}.xml'),
                    {'density': str(density)}, res, args.spp)
                img = render_passes(scene, spp, args.seed, label=f'{name} D={density:g}')
                hair, skin = dachshund.FIGURES[name]
                panels.append(label_image(tonemap(img), [
                    f'{title}: fur sRGB {hair}, skin sRGB {skin}',
                    f'{coat}; A_h 0.15, n 100, Kd 0.5, Ks 0.5, Kd_skin 1.0']))
            rows.append(hstack(panels))
        write_png(tmp, vstack(rows))
    print(f'fakefur: figures 4, 5, 6 -> {out}', file=sys.stderr)
    return 0


def cmd_fit(args):
    import numpy as np
    from .fit import FitError, fit, fitted_xml, plot_fit
    defines = parse_defines(args.define)
    names = [n.strip() for n in args.params.split(',') if n.strip()]
    if not names:
        raise CLIError('--params names no parameter')
    out = args.output or default_output(args.scene, '_fitted.xml')
    check_output(out, ('.xml',), 'output')
    if not os.path.isfile(args.scene):
        raise CLIError(f'scene file "{args.scene}" does not exist')
    variant = set_variant(args.variant or ('cuda_ad_rgb' if pick_variant() == 'cuda_ad_rgb'
                                           else 'llvm_ad_rgb'))
    try:
        result = fit(args.scene, args.target, names, iters=args.iters, spp=args.spp or 8,
                     lr=args.lr, defines=defines, seed=args.seed)
    except FitError as e:
        raise CLIError(str(e))
    plot = os.path.splitext(out)[0] + '.png'
    with atomic_outputs([out, plot]) as (tmp_xml, tmp_png):
        fitted_xml(result, tmp_xml, defines)
        plot_fit(result, tmp_png)
    for name, key in result.keys:
        v = np.asarray(result.values[key]).ravel()
        shown = ', '.join(f'{x:.4g}' for x in v[:3]) + (' ...' if v.size > 3 else '')
        print(f'fakefur: {name} = {shown}', file=sys.stderr)
    print(f'fakefur: {len(result.losses)} iterations in {result.seconds:.1f} s ({variant}), '
          f'loss {result.losses[0]:.4g} -> {result.losses[-1]:.4g}; -> {out}, {plot}',
          file=sys.stderr)
    return 0


# -- entry point ---------------------------------------------------------------

def build_parser():
    ap = argparse.ArgumentParser(prog='fakefur', description=__doc__.split('\n')[0])
    sub = ap.add_subparsers(dest='command', required=True, metavar='COMMAND')

    def common(p, scene=True):
        if scene:
            p.add_argument('scene', nargs='?', default=DEFAULT_SCENE,
                           help='XML scene or Python scene script (default: Figure 4)')
            p.add_argument('-D', dest='define', action='append', metavar='name=value',
                           help="set a scene parameter (an XML <default>); repeatable")
        p.add_argument('--spp', type=int, help="samples per pixel (default: the scene's)")
        p.add_argument('--res', metavar='WxH', help="resolution (default: the scene's)")
        p.add_argument('--variant', help='Mitsuba variant (default: cuda, llvm, then scalar)')
        p.add_argument('--seed', type=int, default=0, help='random seed (default 0)')

    p = sub.add_parser('render', help='render a scene to EXR (linear) and PNG (sRGB)')
    common(p)
    p.add_argument('-o', '--output', metavar='OUT.exr',
                   help='output EXR; a PNG is written beside it (default: renders/SCENE.exr)')
    p.set_defaults(func=cmd_render)

    p = sub.add_parser('turntable', help='orbit the camera: an animated GIF and a contact sheet')
    common(p)
    p.add_argument('--frames', type=int, default=24, help='frames in a full turn (default 24)')
    p.add_argument('--fps', type=float, default=12.0, help='GIF frame rate (default 12)')
    p.add_argument('-o', '--output', metavar='OUT.gif',
                   help='output GIF; OUT_sheet.png beside it (default: renders/SCENE.gif)')
    p.set_defaults(func=cmd_turntable)

    p = sub.add_parser('figures', help="the case study's Figures 4, 5 and 6 side by side")
    common(p, scene=False)
    p.add_argument('-o', '--output', metavar='OUT.png',
                   help='output PNG (default: renders/figures.png)')
    p.set_defaults(func=cmd_figures)

    p = sub.add_parser('fit', help='fit fakefur parameters of a scene to a target image')
    p.add_argument('scene', help='XML scene with a fakefur BSDF')
    p.add_argument('target', help='target image: .exr (linear) or .png (sRGB)')
    p.add_argument('--params', required=True, metavar='a,b,...',
                   help='fakefur parameters to fit, e.g. hair_color,density')
    p.add_argument('--iters', type=int, default=100, help='Adam iterations (default 100)')
    p.add_argument('--lr', type=float, default=0.05, help='Adam learning rate (default 0.05)')
    p.add_argument('--spp', type=int, help='samples per pixel per iteration (default 8)')
    p.add_argument('--variant', help='an AD variant (default: cuda_ad_rgb, else llvm_ad_rgb)')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('-D', dest='define', action='append', metavar='name=value',
                   help='set a scene parameter (an XML <default>), e.g. the start value')
    p.add_argument('-o', '--output', metavar='FITTED.xml',
                   help='fitted scene (default: renders/SCENE_fitted.xml); FITTED.png beside '
                        'it: the loss and target / start / fit')
    p.set_defaults(func=cmd_fit)
    return ap


_interrupted = False


def _on_sigint(signum, frame):
    # Mitsuba's own handler cancels a render and re-raises the signal to this one;
    # the render may then fail with a wrapped error: the flag says why.
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def main(argv=None):
    args = build_parser().parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _on_sigint)
    if getattr(args, 'spp', None) is not None and args.spp < 1:
        print(f'fakefur: error: --spp must be >= 1, got {args.spp}', file=sys.stderr)
        return 2
    try:
        return args.func(args)
    except CLIError as e:
        print(f'fakefur: error: {e}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('\nfakefur: interrupted; no output written', file=sys.stderr)
        return 130
    except Exception as e:  # an unexpected failure: still one line, no traceback
        if _interrupted:
            print('\nfakefur: interrupted; no output written', file=sys.stderr)
            return 130
        print(f'fakefur: error: {mitsuba_message(e)}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
