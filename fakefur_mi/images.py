"""Images in and out: EXR (OpenEXR), PNG, the sRGB curve, atomic writes, panels.

Every function here works on numpy arrays (H, W, 3) and raises
:class:`ImageError` (one line naming the file and the problem) on bad input.
Renders are linear RGB; PNGs are 8-bit sRGB. The sRGB transfer function is
colour-science's IEC 61966-2-1 pair, the same one that decodes the model's sRGB
8-bit default colours (:func:`fakefur_mi.srgb8_to_linear`).
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import tempfile
import warnings
from typing import Any, Iterator, Mapping, Optional, Sequence
from types import ModuleType

import numpy as np
from numpy.typing import ArrayLike


class ImageError(OSError):
    """An image could not be read or written: the message names the file."""


def _colour() -> ModuleType:
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # colour warns about optional scipy/matplotlib
        import colour
    return colour


def linear_to_srgb(x: ArrayLike) -> np.ndarray:
    """sRGB-encoded values (IEC 61966-2-1) of linear values in [0, 1] (float64)."""
    return _colour().cctf_encoding(np.clip(np.asarray(x, np.float64), 0.0, 1.0),
                                   function='sRGB')


def srgb_to_linear(x: ArrayLike) -> np.ndarray:
    """Linear values of sRGB-encoded values in [0, 1] (float64)."""
    return _colour().cctf_decoding(np.asarray(x, np.float64), function='sRGB')


def as_rgb(img: np.ndarray) -> np.ndarray:
    """An image (H, W, C) as RGB (H, W, 3): a mono variant's luminance (C = 1) as grey,
    the first three channels of any other."""
    img = np.asarray(img)
    if img.ndim == 3 and img.shape[-1] == 1:
        return np.repeat(img, 3, axis=-1)
    return img[..., :3]


def tonemap(img: np.ndarray) -> np.ndarray:
    """Linear RGB (or a mono variant's luminance) -> 8-bit sRGB (clipped to [0, 1]), as a
    uint8 array (H, W, 3)."""
    return (linear_to_srgb(as_rgb(img)) * 255 + 0.5).astype(np.uint8)


def umask_mode() -> int:
    """The mode a new file gets under the process's umask (0666 & ~umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


TEMP_PREFIX = '.fakefur-'


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale(folder: str) -> None:
    """Remove ``.fakefur-PID-*`` temporaries in ``folder`` that the user owns and whose
    process is gone (left by a crash that no handler could catch, e.g. a segfault)."""
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        m = re.match(re.escape(TEMP_PREFIX) + r'(\d+)-', name)
        if not m or _pid_alive(int(m.group(1))):
            continue
        path = os.path.join(folder, name)
        with contextlib.suppress(OSError):
            if os.stat(path).st_uid == os.getuid():
                os.remove(path)


def writable_folder(path: str) -> Optional[str]:
    """None if a file can be written at ``path`` (its folder exists and takes files, or
    can be made), else one line saying why. Creates nothing that stays."""
    folder = os.path.dirname(os.path.abspath(path))
    probe = folder
    while not os.path.isdir(probe):
        if os.path.exists(probe):
            return f'cannot write "{path}": "{probe}" is not a folder'
        probe = os.path.dirname(probe)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f'{TEMP_PREFIX}{os.getpid()}-probe-', dir=probe)
        os.close(fd)
        os.remove(tmp)
    except OSError as e:
        return f'cannot write "{path}": {e.strerror or e} ("{probe}")'
    return None


@contextlib.contextmanager
def atomic_outputs(paths: Sequence[str]) -> Iterator[list[str]]:
    """Yield temporary paths beside ``paths``; move them into place only on success.

    The folders are checked (and made) first; the temporaries are only named here
    (``.fakefur-PID-*``, hidden) and come into being when the caller writes them, so
    a crash before then leaves nothing. On any failure, interruption or SIGTERM /
    SIGHUP (the fakefur command turns those into exceptions) the temporaries that
    exist are removed and the targets are untouched. Files get the umask's mode.
    Stale temporaries of dead processes in those folders are swept away.
    """
    tmps, made = [], []
    try:
        for p in paths:
            problem = writable_folder(p)
            if problem:
                raise ImageError(problem)
            d = os.path.dirname(os.path.abspath(p))
            missing = d
            while not os.path.isdir(missing):
                made.append(missing)
                missing = os.path.dirname(missing)
            try:
                os.makedirs(d, exist_ok=True)
            except OSError as e:
                raise ImageError(f'cannot write "{p}": {e.strerror or e}') from None
            sweep_stale(d)
            token = secrets.token_hex(4)
            tmps.append(os.path.join(d, f'{TEMP_PREFIX}{os.getpid()}-{token}'
                                        f'{os.path.splitext(p)[1]}'))
        yield list(tmps)
        mode = umask_mode()
        for tmp, p in zip(tmps, paths):
            if not os.path.exists(tmp):
                raise ImageError(f'"{p}" was not written')
            os.chmod(tmp, mode)
            os.replace(tmp, p)
        tmps, made = [], []
    finally:
        for tmp in tmps:
            with contextlib.suppress(OSError):
                os.remove(tmp)
        for d in sorted(set(made), key=len, reverse=True):  # the folders it made, if empty
            with contextlib.suppress(OSError):
                os.rmdir(d)


def write_exr(path: str, img: np.ndarray, meta: Optional[Mapping[str, Any]] = None,
              layers: Optional[Mapping[str, np.ndarray]] = None) -> None:
    """A linear RGB EXR with ``meta`` as fakefur_* header attributes (and extra
    RGB ``layers``, name -> image); a mono variant's luminance is written as grey."""
    import OpenEXR
    header = {'compression': OpenEXR.ZIP_COMPRESSION, 'type': OpenEXR.scanlineimage}
    header.update({f'fakefur_{k}': v for k, v in (meta or {}).items()})
    channels = {'RGB': np.ascontiguousarray(as_rgb(img), dtype=np.float32)}
    for name, layer in (layers or {}).items():
        channels[f'{name}.RGB'] = np.ascontiguousarray(as_rgb(layer), dtype=np.float32)
    OpenEXR.File(header, channels).write(path)


def read_exr(path: str) -> tuple[np.ndarray, dict[str, Any]]:
    """(image (H, W, 3) float32, header dict) of an RGB or RGBA EXR."""
    import OpenEXR
    if not os.path.isfile(path):
        raise ImageError(f'"{path}" does not exist')
    try:
        f = OpenEXR.File(path)
        ch = f.channels()
    except Exception as e:
        raise ImageError(f'cannot read "{path}" as an EXR: {e}') from None
    for name in ('RGB', 'RGBA'):
        if name in ch:
            return np.asarray(ch[name].pixels)[..., :3], f.header()
    raise ImageError(f'"{path}" has channels {", ".join(ch)}; it needs RGB or RGBA')


def write_png(path: str, rgb8: np.ndarray) -> None:
    from PIL import Image
    Image.fromarray(rgb8).save(path, format='PNG')


def read_linear(path: str) -> np.ndarray:
    """A picture as linear RGB float64 (H, W, 3): an EXR as is, a PNG decoded from sRGB."""
    ext = os.path.splitext(path)[1].lower()
    if not os.path.isfile(path):
        raise ImageError(f'"{path}" does not exist')
    if ext == '.exr':
        return np.asarray(read_exr(path)[0], np.float64)
    if ext == '.png':
        from PIL import Image
        try:
            im = Image.open(path)
            im.load()
        except Exception as e:
            raise ImageError(f'cannot read "{path}" as a PNG: {e}') from None
        if im.mode not in ('RGB', 'RGBA'):
            raise ImageError(f'"{path}" is a {im.mode} PNG; it needs RGB or RGBA')
        return srgb_to_linear(np.asarray(im, np.float64)[..., :3] / 255.0)
    raise ImageError(f'"{path}" must be an .exr or a .png')


# -- panels: figures made of several renders ------------------------------------

def contact_sheet(frames: Sequence[np.ndarray], cols: int, gap: int = 4) -> np.ndarray:
    h, w = frames[0].shape[:2]
    rows = -(-len(frames) // cols)
    sheet = np.full((rows * h + (rows - 1) * gap, cols * w + (cols - 1) * gap, 3), 255, np.uint8)
    for i, f in enumerate(frames):
        r, c = divmod(i, cols)
        sheet[r * (h + gap):r * (h + gap) + h, c * (w + gap):c * (w + gap) + w] = f
    return sheet


def hstack(images: Sequence[np.ndarray], gap: int = 6) -> np.ndarray:
    sep = np.full((images[0].shape[0], gap, 3), 255, np.uint8)
    return np.concatenate(sum(([sep, im] for im in images[1:]), [images[0]]), axis=1)


def vstack(images: Sequence[np.ndarray], gap: int = 6) -> np.ndarray:
    sep = np.full((gap, images[0].shape[1], 3), 255, np.uint8)
    return np.concatenate(sum(([sep, im] for im in images[1:]), [images[0]]), axis=0)


def label_image(rgb8: np.ndarray, lines: Sequence[str], height: int = 44) -> np.ndarray:
    """The image with a white caption band of text lines below it."""
    from PIL import Image, ImageDraw, ImageFont
    h, w = rgb8.shape[:2]
    canvas = Image.new('RGB', (w, h + height), 'white')
    canvas.paste(Image.fromarray(rgb8), (0, 0))
    draw = ImageDraw.Draw(canvas)
    font = ImageFont.load_default(size=15)
    for i, line in enumerate(lines):
        draw.text((8, h + 4 + 19 * i), line, fill=(20, 20, 20), font=font)
    return np.array(canvas)
