"""The ``fakefur`` command: a parser over the library's modules.

    fakefur render [SCENE] [-o OUT.exr] [--spp N] [--res WxH] [--variant V]
                   [--seed S] [-D name=value ...]
    fakefur turntable [SCENE] --frames N [-o OUT.gif] [...]
    fakefur figures [-o OUT.png] [...]
    fakefur fit SCENE TARGET --params a,b,... [...]
    fakefur comb MESH -o OUT.ply [--comb X,Y,Z | --from X,Y,Z] [--down W] [--lift DEG]
    fakefur view [SCENE] [-o FOLDER] [--res WxH] [--spp N] [--host H] [--port P]

SCENE is a Mitsuba XML file or a Python scene script (a ``.py`` file whose
``make_scene(**params)`` returns a dict scene); the default is the case study's
Figure 4 Dachshund, shipped with the package. Bad input gets one line on stderr
(``fakefur: error: ...``) and a non-zero exit; output files are written whole
or not at all.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import sys
import threading
import time
from typing import Any, Callable, NoReturn, Optional, Sequence
from types import FrameType

from .images import ImageError
from .scene import SceneError


class CLIError(Exception):
    """A problem with the user's input: printed as one line, exit status 2."""


# -- argument types: each checks one value and names it in its error -------------

def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a whole number, got "{text}"')
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be >= 1, got {value}')
    return value


def at_least_two(text: str) -> int:
    value = positive_int(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f'must be >= 2, got {value}')
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number, got "{text}"')
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'must be a number > 0, got {text}')
    return value


def resolution(text: str) -> tuple[int, int]:
    m = re.fullmatch(r'(\d+)[xX](\d+)', text)
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise argparse.ArgumentTypeError(f'bad value "{text}": expected WIDTHxHEIGHT, '
                                         'e.g. 640x320')
    return int(m.group(1)), int(m.group(2))


def define(text: str) -> tuple[str, str]:
    m = re.fullmatch(r'([A-Za-z_][A-Za-z0-9_]*)=(.*)', text)
    if not m or m.group(2) == '':
        raise argparse.ArgumentTypeError(f'bad value "{text}": expected name=value')
    return m.group(1), m.group(2)


def view_define(text: str) -> tuple[int, tuple[str, str]]:
    m = re.fullmatch(r'(\d+):(.*)', text)
    if not m or int(m.group(1)) < 1:
        raise argparse.ArgumentTypeError(f'bad value "{text}": expected N:name=value, N >= 1')
    return int(m.group(1)), define(m.group(2))


def vector3(text: str) -> tuple[float, ...]:
    try:
        v = [float(c) for c in text.split(',')]
    except ValueError:
        v = []
    if len(v) != 3 or not all(math.isfinite(c) for c in v):
        raise argparse.ArgumentTypeError(f'bad value "{text}": expected X,Y,Z, e.g. -1,0,0')
    return tuple(v)


def output_path(*exts: str) -> Callable[[str], str]:
    """An argument type for an output file that must end in one of ``exts`` and whose
    folder takes files (checked before any work)."""
    from .images import writable_folder

    def check(text: str) -> str:
        if os.path.splitext(text)[1].lower() not in exts:
            raise argparse.ArgumentTypeError(f'"{text}" must end in ' + ' or '.join(exts))
        if os.path.isdir(text):
            raise argparse.ArgumentTypeError(f'"{text}" is a directory')
        problem = writable_folder(text)
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return text
    check.__name__ = 'output file'
    return check


def existing_file(text: str) -> str:
    if not os.path.isfile(text):
        raise argparse.ArgumentTypeError(f'"{text}" does not exist')
    return text


class Parser(argparse.ArgumentParser):
    """argparse, with its errors as the one line every fakefur error is."""

    def error(self, message: str) -> NoReturn:
        raise CLIError(message)


# -- commands --------------------------------------------------------------------

def default_output(scene_path: str, ext: str) -> str:
    stem = os.path.splitext(os.path.basename(scene_path))[0]
    return os.path.join('renders', stem + ext)


def check_out(path: str) -> str:
    """Refuse a default output that cannot be written, before any work (a given -o is
    checked by its argparse type)."""
    from .images import writable_folder
    problem = writable_folder(path)
    if problem:
        raise CLIError(problem)
    return path


_appender = None


def log_to_stderr() -> None:
    """Send Mitsuba's log (its warnings, fakefur's too) to stderr, where the command's
    own messages go, instead of Mitsuba's default stdout."""
    global _appender
    import mitsuba as mi
    if _appender is not None:
        return

    class StderrAppender(mi.Appender):
        def append(self, level: Any, text: str) -> None:
            from .scene import Progress
            if Progress.open:
                sys.stderr.write('\n')
                Progress.open = False
            sys.stderr.write(text + '\n')

        def log_progress(self, progress: float, name: str, formatted: str, eta: str,
                         ptr: Any = None) -> None:
            pass  # fakefur draws its own progress bars

    logger = mi.logger()
    logger.clear_appenders()
    _appender = StderrAppender()
    logger.add_appender(_appender)


def use_variant(requested: Optional[str]) -> str:
    from .scene import set_variant
    variant = set_variant(requested)
    log_to_stderr()
    print(f'fakefur: using variant {variant}', file=sys.stderr)
    return variant


def cmd_render(args: argparse.Namespace) -> int:
    from .images import atomic_outputs, tonemap, write_exr, write_png
    from .scene import prepared_scene, render_passes
    out = args.output or check_out(default_output(args.scene, '.exr'))
    png = os.path.splitext(out)[0] + '.png'
    variant = use_variant(args.variant)
    defines = dict(args.define)
    scene, spp = prepared_scene(args.scene, defines, args.res, args.spp)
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


def cmd_turntable(args: argparse.Namespace) -> int:
    import mitsuba as mi
    import numpy as np
    from PIL import Image
    from .images import atomic_outputs, contact_sheet, tonemap, write_png
    from .scene import Progress, orbit_target, orbit_transform, prepared_scene
    out = args.output or check_out(default_output(args.scene, '.gif'))
    sheet = os.path.splitext(out)[0] + '_sheet.png'
    use_variant(args.variant)
    scene, spp = prepared_scene(args.scene, dict(args.define), args.res, args.spp)
    origin, target = orbit_target(scene)
    params = mi.traverse(scene.sensors()[0])
    frames = []
    with atomic_outputs([out, sheet]) as (tmp_gif, tmp_sheet):
        progress = Progress(args.frames, 'turntable')
        for k in range(args.frames):
            params['to_world'] = orbit_transform(origin, target, 2 * math.pi * k / args.frames)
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


def cmd_figures(args: argparse.Namespace) -> int:
    from .figures import render_figures
    from .images import atomic_outputs, write_png
    out = args.output or check_out(os.path.join('renders', 'figures.png'))
    use_variant(args.variant)
    with atomic_outputs([out]) as (tmp,):
        write_png(tmp, render_figures(args.res, args.spp, args.seed))
    print(f'fakefur: figures 4, 5 and 6 -> {out}', file=sys.stderr)
    return 0


def cmd_fit(args: argparse.Namespace) -> int:
    import numpy as np
    from .fit import EXTEND_MAX, FitError, FitOptions, fit, fitted_xml, plot_fit, pyplot
    from .images import atomic_outputs
    from .scene import pick_ad_variant
    try:
        pyplot()  # before any work: the plot needs the "fit" extra
    except FitError as e:
        raise CLIError(str(e))
    names = [n.strip() for n in args.params.split(',') if n.strip()]
    if not names:
        raise CLIError('--params names no parameter')
    out = args.output or check_out(default_output(args.scene, '_fitted.xml'))
    plot = os.path.splitext(out)[0] + '.png'
    views: list[dict[str, str]] = [{} for _ in args.target]
    for index, (name, value) in args.view:
        if index > len(views):
            raise CLIError(f'--view {index}:{name}={value}: there are only {len(views)} '
                           'targets')
        views[index - 1][name] = value
    variant = use_variant(pick_ad_variant(args.variant))
    defines = dict(args.define)
    try:
        options = FitOptions(iters=args.iters, spp=args.spp or 8, lr=args.lr, seed=args.seed,
                             stop=lambda: _interrupted, report=not args.no_report,
                             global_search=not args.no_global)
        result = fit(args.scene, list(args.target), names, options, defines, views)
        with atomic_outputs([out, plot]) as (tmp_xml, tmp_png):
            fitted_xml(result, tmp_xml, defines)
            plot_fit(result, tmp_png)
    except FitError as e:
        raise CLIError(str(e))
    stage = result.stage
    if stage is not None:
        best = stage.starts[stage.best]
        print(f'fakefur: global stage: {len(stage.starts)} starts of '
              f'{", ".join(stage.names)} at 1/{stage.factor} resolution in '
              f'{stage.seconds:.1f} s; the best, from '
              + ', '.join(f'{n} {np.exp(v):.3g}' for n, v in zip(stage.names, best['start']))
              + ', went on', file=sys.stderr)
    report = result.after
    if report is not None:
        print(f'fakefur: what the target constrains, after the fit '
              f'({result.report_seconds:.1f} s):', file=sys.stderr)
        for line in report.lines():
            print(f'fakefur:   {line}', file=sys.stderr)
    for w in (report.warnings() if report else []):
        print(f'fakefur: warning: {w}', file=sys.stderr)
    if result.extended:
        print(f'fakefur: the fit was still moving when its {len(result.losses) - result.extended}'
              f' iterations (--iters) were spent: it went on for {result.extended} more '
              f'(at most {EXTEND_MAX:g}x --iters more, as far as its last step went)',
              file=sys.stderr)
    if not result.converged and not result.interrupted:
        print(f'fakefur: warning: the loss was still falling beyond its noise after '
              f'{len(result.losses)} iterations: more --iters would lower it',
              file=sys.stderr)
    for name, key in result.keys:
        v = np.asarray(result.values[key]).ravel()
        shown = ', '.join(f'{x:.4g}' for x in v[:3]) + (' ...' if v.size > 3 else '')
        print(f'fakefur: {name} = {shown}', file=sys.stderr)
    views_text = f', {len(views)} views' if len(views) > 1 else ''
    print(f'fakefur: {len(result.losses)} iterations in {result.seconds:.1f} s ({variant}'
          f'{views_text}), loss {result.losses[0]:.4g} -> {result.losses[-1]:.4g}; -> {out}, '
          f'{plot}', file=sys.stderr)
    if result.interrupted:
        print(f'fakefur: interrupted after {len(result.losses)} of {args.iters} iterations: '
              f'wrote the parameters of the last one', file=sys.stderr)
        return 130
    return 0


def cmd_comb(args: argparse.Namespace) -> int:
    import mitsuba as mi
    from .comb import CombError, comb_mesh_file
    if mi.variant() is None:
        mi.set_variant('scalar_rgb')  # the comb only reads the mesh
    log_to_stderr()
    try:
        info = comb_mesh_file(args.mesh, args.output, comb=args.comb, origin=args.origin,
                              down=args.down, lift=args.lift, smooth=args.smooth,
                              up=args.up)
    except CombError as e:
        raise CLIError(str(e))
    if info['dropped']:
        print(f'fakefur: warning: {info["dropped"]} of the {info["faces"]} triangles of '
              f'"{args.mesh}" are degenerate or repeated: the smoothing passes over them, '
              'and the output keeps them', file=sys.stderr)
    print(f'fakefur: {info["vertices"]} vertices, {info["faces"]} triangles, comb '
          f'{info["intent"]}, lift {args.lift:g} deg -> {args.output} (vertex_hair)',
          file=sys.stderr)
    return 0


def cmd_layer(args: argparse.Namespace) -> int:
    from .layer_export import write_layer_scene
    use_variant(args.variant)
    paths = write_layer_scene(args.scene, args.output, dict(args.define))
    print(f'fakefur: what the loaders grow in {args.scene} -> {paths[0]}' +
          (f' (and {len(paths) - 1} files beside it)' if len(paths) > 1 else '') +
          '; load it with mi.load_file after import fakefur_mi', file=sys.stderr)
    return 0


def port_number(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a whole number, got "{text}"')
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f'must be in [0, 65535], got {value}')
    return value


def output_folder(text: str) -> str:
    """An argument type for a folder that saved files go into (made if missing)."""
    from .images import writable_folder
    if os.path.exists(text) and not os.path.isdir(text):
        raise argparse.ArgumentTypeError(f'"{text}" is not a folder')
    problem = writable_folder(os.path.join(text, 'probe'))
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return text


def cmd_view(args: argparse.Namespace) -> int:
    try:
        import aiohttp  # noqa: F401
    except ImportError:
        raise CLIError('fakefur view serves its page with aiohttp, which is not installed: '
                       'pip install "fakefur_mi[view]"') from None
    # Ctrl-C. Each frame's mi.render installs Mitsuba's own SIGINT handler, which logs
    # through Mitsuba's logger (a Python appender here, log_to_stderr) from inside the
    # signal handler, on whichever thread the signal interrupts: with the render thread
    # in Python that deadlocked (the GIL against the logger's lock; the suite's Ctrl-C
    # test hung on both sides of it). So SIGINT is blocked here, before Dr.Jit or the
    # server start a thread (they inherit the mask), and one thread takes it with
    # sigwait and stops the server: no handler runs in a signal's context.
    main_thread = threading.current_thread() is threading.main_thread()
    if main_thread:
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        return _serve_view(args, main_thread)
    finally:
        if main_thread:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


def _serve_view(args: argparse.Namespace, main_thread: bool) -> int:
    """cmd_view's server, with SIGINT blocked where it runs in the main thread."""
    import asyncio
    import webbrowser
    from .viewer import View, ViewError
    from .webview import ViewServer
    variant = use_variant(args.variant)
    if not (variant.endswith('_rgb') and variant.split('_')[0] in ('llvm', 'cuda')):
        raise CLIError(f'fakefur view needs an llvm_*_rgb or cuda_*_rgb variant (a frame '
                       f'must take milliseconds), not "{variant}"')
    try:
        view = View(args.scene, dict(args.define), res=args.res or (320, 160),
                    spp=args.spp or 256)
    except ViewError as e:
        raise CLIError(str(e)) from None
    server = ViewServer(view, args.output, host=args.host, port=args.port)

    def ready(url: str) -> None:
        print(f'fakefur view: {url}', flush=True)
        print('fakefur view: Ctrl-C stops it; saved images and looks go to '
              f'{os.path.abspath(args.output)}', file=sys.stderr, flush=True)
        shows = os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY') or \
            sys.platform in ('darwin', 'win32')
        if shows and not args.no_browser:
            threading.Thread(target=webbrowser.open, args=(url,), daemon=True).start()
        if main_thread:
            threading.Thread(target=stop_on_sigint, daemon=True,
                             name='fakefur-sigint').start()

    def stop_on_sigint() -> None:
        signal.sigwait({signal.SIGINT})
        server.stop()

    try:
        asyncio.run(server.serve(ready))
    except ViewError as e:
        raise CLIError(str(e)) from None
    print('fakefur view: stopped', file=sys.stderr)
    return 0


# -- the parser --------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    from .comb import DEFAULT_DOWN, DEFAULT_LIFT, DEFAULT_SMOOTH
    from .scene import default_scene
    ap = Parser(prog='fakefur', description=__doc__.split('\n')[0])
    sub = ap.add_subparsers(dest='command', required=True, metavar='COMMAND',
                            parser_class=Parser)

    def common(p: argparse.ArgumentParser, scene: bool = True) -> None:
        if scene:
            p.add_argument('scene', nargs='?', default=default_scene(), type=existing_file,
                           help='XML scene or Python scene script (default: Figure 4)')
            p.add_argument('-D', dest='define', action='append', metavar='name=value',
                           type=define, default=[],
                           help="set a scene parameter (an XML <default>); repeatable")
        p.add_argument('--spp', type=positive_int,
                       help="samples per pixel (default: the scene's)")
        p.add_argument('--res', metavar='WxH', type=resolution,
                       help="resolution (default: the scene's)")
        p.add_argument('--variant', help='Mitsuba variant (default: cuda, llvm, then scalar)')
        p.add_argument('--seed', type=int, default=0, help='random seed (default 0)')

    p = sub.add_parser('render', help='render a scene to EXR (linear) and PNG (sRGB)')
    common(p)
    p.add_argument('-o', '--output', metavar='OUT.exr', type=output_path('.exr'),
                   help='output EXR; a PNG is written beside it (default: renders/SCENE.exr)')
    p.set_defaults(func=cmd_render)

    p = sub.add_parser('turntable', help='orbit the camera: an animated GIF and a contact sheet')
    common(p)
    p.add_argument('--frames', type=at_least_two, default=24,
                   help='frames in a full turn (default 24)')
    p.add_argument('--fps', type=positive_float, default=12.0,
                   help='GIF frame rate (default 12)')
    p.add_argument('-o', '--output', metavar='OUT.gif', type=output_path('.gif'),
                   help='output GIF; OUT_sheet.png beside it (default: renders/SCENE.gif)')
    p.set_defaults(func=cmd_turntable)

    p = sub.add_parser('figures', help="the case study's Figures 4, 5 and 6 side by side")
    common(p, scene=False)
    p.add_argument('-o', '--output', metavar='OUT.png', type=output_path('.png'),
                   help='output PNG (default: renders/figures.png)')
    p.set_defaults(func=cmd_figures)

    p = sub.add_parser('fit', help='fit fakefur parameters of a scene to a target image')
    p.add_argument('scene', type=existing_file, help='XML scene with a fakefur BSDF')
    p.add_argument('target', type=existing_file, nargs='+',
                   help='target image(s): .exr (linear) or .png (sRGB); several are views '
                        'fitted together (see --view)')
    p.add_argument('--view', action='append', default=[], type=view_define,
                   metavar='N:name=value',
                   help='a scene parameter (an XML <default>) for target N only, e.g. '
                        '2:light=1,0,0 (repeatable)')
    p.add_argument('--no-report', action='store_true',
                   help="skip the report of what the target constrains (it costs a few "
                        "renders)")
    p.add_argument('--no-global', action='store_true',
                   help='skip the global stage (short fits from a grid of the exponent, '
                        'density, ... on a log scale at low resolution) before the fit')
    p.add_argument('--params', required=True, metavar='a,b,...',
                   help='fakefur parameters to fit, e.g. hair_color,density')
    p.add_argument('--iters', type=positive_int, default=100,
                   help='Adam iterations (default 100): the fit stops sooner once its loss '
                        'no longer falls beyond its noise, and goes on, up to 2x more, '
                        'while its last step still moves it')
    p.add_argument('--lr', type=positive_float, default=0.05,
                   help='Adam learning rate (default 0.05)')
    p.add_argument('--spp', type=positive_int,
                   help='samples per pixel per iteration (default 8)')
    p.add_argument('--variant', help='an AD variant (default: cuda_ad_rgb, else llvm_ad_rgb)')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('-D', dest='define', action='append', metavar='name=value', type=define,
                   default=[], help='set a scene parameter (an XML <default>), e.g. the '
                                    'start value')
    p.add_argument('-o', '--output', metavar='FITTED.xml', type=output_path('.xml'),
                   help='fitted scene (default: renders/SCENE_fitted.xml); FITTED.png beside '
                        'it: the loss and target / start / fit')
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser('comb', help='comb a smooth per-vertex hair direction onto a mesh '
                                    '(PLY with vertex_hair)')
    p.add_argument('mesh', type=existing_file, help='OBJ, PLY or Mitsuba .serialized mesh')
    p.add_argument('-o', '--output', metavar='OUT.ply', required=True,
                   type=output_path('.ply'), help='the combed mesh (binary PLY)')
    how = p.add_mutually_exclusive_group()
    how.add_argument('--comb', metavar='X,Y,Z', type=vector3,
                     help='the direction the coat is combed in, e.g. head to tail '
                          '(default: along the longest horizontal side of the bounding '
                          'box, towards its negative end)')
    how.add_argument('--from', dest='origin', metavar='X,Y,Z', type=vector3,
                     help='a point the hair flows away from (e.g. the nose): a '
                          'root-to-tip axis that follows the body')
    p.add_argument('--down', type=float, default=DEFAULT_DOWN, metavar='W',
                   help=f'how strongly the hair turns down the flanks and limbs '
                        f'(default {DEFAULT_DOWN:g}; 0: not at all)')
    p.add_argument('--up', metavar='X,Y,Z', type=vector3, default=(0.0, 1.0, 0.0),
                   help="the mesh's up direction (default 0,1,0)")
    p.add_argument('--lift', type=float, default=DEFAULT_LIFT, metavar='DEG',
                   help=f'angle of the hair out of the skin, degrees (default '
                        f'{DEFAULT_LIFT:g})')
    p.add_argument('--smooth', type=positive_float, default=DEFAULT_SMOOTH,
                   help=f'smoothing, in mean edge lengths of diffusion (default '
                        f'{DEFAULT_SMOOTH:g})')
    p.set_defaults(func=cmd_comb)

    p = sub.add_parser('layer', help='write a scene with what the loaders grow (layers, '
                                     "curvature, the hybrid's strands), for Mitsuba's own "
                                     'mi.load_file')
    p.add_argument('scene', type=existing_file, help='XML scene or Python scene script')
    p.add_argument('-D', dest='define', action='append', metavar='name=value', type=define,
                   default=[], help="set a scene parameter (an XML <default>); repeatable")
    p.add_argument('-o', '--output', metavar='OUT.xml', required=True,
                   type=output_path('.xml'),
                   help='the scene (its meshes, shells and strands beside it)')
    p.add_argument('--variant', help='Mitsuba variant to grow the layer in (default: cuda, '
                                     'llvm, then scalar)')
    p.set_defaults(func=cmd_layer)

    p = sub.add_parser('view', help='turn the scene and tune its coat live, in the browser')
    p.add_argument('scene', nargs='?', default=default_scene(), type=existing_file,
                   help='XML scene or Python scene script (default: Figure 4)')
    p.add_argument('-D', dest='define', action='append', metavar='name=value', type=define,
                   default=[], help='set a scene parameter (an XML <default>); repeatable')
    p.add_argument('--res', metavar='WxH', type=resolution,
                   help='resolution to start at (default 320x160)')
    p.add_argument('--spp', type=positive_int,
                   help='samples per pixel to accumulate while nothing changes (default 256)')
    p.add_argument('--variant', help='an llvm or cuda RGB variant (default: cuda, else llvm)')
    p.add_argument('--host', default='127.0.0.1',
                   help='address to listen on (default 127.0.0.1: this machine only)')
    p.add_argument('--port', type=port_number, default=0,
                   help='port (default 0: a free one; the URL says which)')
    p.add_argument('-o', '--output', metavar='FOLDER', type=output_folder,
                   default=os.path.join('renders', 'view'),
                   help='where "save" writes SCENE-NNN.exr/.png/.xml (default renders/view)')
    p.add_argument('--no-browser', action='store_true', help='do not open a browser')
    p.set_defaults(func=cmd_view)
    return ap


# -- entry point -------------------------------------------------------------------

_interrupted = False


class Terminated(BaseException):
    """SIGTERM or SIGHUP: unwinds like Ctrl-C, so that no temporary file stays."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


_terminated = None


def _on_terminate(signum: int, frame: Optional[FrameType]) -> None:
    # raised inside a render, it may come back wrapped: the flag says why
    global _terminated
    _terminated = signum
    raise Terminated(signum)


def _on_sigint(signum: int, frame: Optional[FrameType]) -> None:
    # Mitsuba's own handler cancels a render and re-raises the signal to this one;
    # the render may then fail with a wrapped error: the flag says why.
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def error(message: object, status: int = 2) -> int:
    """Print the one line every fakefur error is; return the exit status."""
    from .scene import Progress
    if Progress.open:  # a progress bar's line is unfinished
        print(file=sys.stderr)
        Progress.open = False
    print(f'fakefur: error: {message}', file=sys.stderr)
    return status


def main(argv: Optional[Sequence[str]] = None) -> int:
    from .scene import mitsuba_message
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _on_sigint)
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, _on_terminate)
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except (CLIError, SceneError, ImageError) as e:
        return error(e)
    except KeyboardInterrupt:
        print('\nfakefur: interrupted; no output written', file=sys.stderr)
        return 130
    except Terminated as t:
        return _terminated_exit(t.signum)
    except Exception as e:  # an unexpected failure: still one line, no traceback
        if _interrupted:
            print('\nfakefur: interrupted; no output written', file=sys.stderr)
            return 130
        if _terminated is not None:
            return _terminated_exit(_terminated)
        return error(mitsuba_message(e), 1)


def _terminated_exit(signum: int) -> int:
    print(f'\nfakefur: {signal.Signals(signum).name}; no output written', file=sys.stderr)
    return 128 + signum


if __name__ == '__main__':
    sys.exit(main())
