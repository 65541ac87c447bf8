"""Images in and out: EXR (OpenEXR), PNG, the sRGB curve, atomic writes, panels.

Every function here works on numpy arrays (H, W, 3) and raises
:class:`ImageError` (one line naming the file and the problem) on bad input.
Renders are linear RGB; PNGs are 8-bit sRGB. The sRGB transfer function is
colour-science's IEC 61966-2-1 pair, the same one that decodes the model's sRGB
8-bit default colours (:func:`fakefur_mi.srgb8_to_linear`).
"""

import contextlib
import os
import tempfile
import warnings

import numpy as np


class ImageError(OSError):
    """An image could not be read or written: the message names the file."""


def _colour():
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # colour warns about optional scipy/matplotlib
        import colour
    return colour


def linear_to_srgb(x):
    """sRGB-encoded values (IEC 61966-2-1) of linear values in [0, 1] (float64)."""
    return _colour().cctf_encoding(np.clip(np.asarray(x, np.float64), 0.0, 1.0),
                                   function='sRGB')


def srgb_to_linear(x):
    """Linear values of sRGB-encoded values in [0, 1] (float64)."""
    return _colour().cctf_decoding(np.asarray(x, np.float64), function='sRGB')


def tonemap(img):
    """Linear RGB -> 8-bit sRGB (clipped to [0, 1]), as a uint8 array (H, W, 3)."""
    return (linear_to_srgb(np.asarray(img)[..., :3]) * 255 + 0.5).astype(np.uint8)


def umask_mode():
    """The mode a new file gets under the process's umask (0666 & ~umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_outputs(paths):
    """Yield temporary paths beside ``paths``; move them into place only on success.

    The temporaries are hidden (``.fakefur-*``) and get the umask's mode, so the
    finished files look like any file the user writes. On any failure or
    interruption they are removed and the targets are untouched.
    """
    tmps = []
    try:
        for p in paths:
            d = os.path.dirname(os.path.abspath(p))
            try:
                os.makedirs(d, exist_ok=True)
                fd, tmp = tempfile.mkstemp(prefix='.fakefur-', suffix=os.path.splitext(p)[1],
                                           dir=d)
                os.close(fd)
                tmps.append(tmp)
                os.chmod(tmp, umask_mode())
            except OSError as e:
                raise ImageError(f'cannot write "{p}": {e.strerror or e}') from None
        yield list(tmps)
        for tmp, p in zip(tmps, paths):
            os.replace(tmp, p)
        tmps = []
    finally:
        for tmp in tmps:
            with contextlib.suppress(OSError):
                os.remove(tmp)


def write_exr(path, img, meta=None, layers=None):
    """A linear RGB EXR with ``meta`` as fakefur_* header attributes (and extra
    RGB ``layers``, name -> image)."""
    import OpenEXR
    header = {'compression': OpenEXR.ZIP_COMPRESSION, 'type': OpenEXR.scanlineimage}
    header.update({f'fakefur_{k}': v for k, v in (meta or {}).items()})
    channels = {'RGB': np.ascontiguousarray(np.asarray(img)[..., :3], dtype=np.float32)}
    for name, layer in (layers or {}).items():
        channels[f'{name}.RGB'] = np.ascontiguousarray(layer[..., :3], dtype=np.float32)
    OpenEXR.File(header, channels).write(path)


def read_exr(path):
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


def write_png(path, rgb8):
    from PIL import Image
    Image.fromarray(rgb8).save(path, format='PNG')


def read_linear(path):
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

def contact_sheet(frames, cols, gap=4):
    h, w = frames[0].shape[:2]
    rows = -(-len(frames) // cols)
    sheet = np.full((rows * h + (rows - 1) * gap, cols * w + (cols - 1) * gap, 3), 255, np.uint8)
    for i, f in enumerate(frames):
        r, c = divmod(i, cols)
        sheet[r * (h + gap):r * (h + gap) + h, c * (w + gap):c * (w + gap) + w] = f
    return sheet


def hstack(images, gap=6):
    sep = np.full((images[0].shape[0], gap, 3), 255, np.uint8)
    return np.concatenate(sum(([sep, im] for im in images[1:]), [images[0]]), axis=1)


def vstack(images, gap=6):
    sep = np.full((gap, images[0].shape[1], 3), 255, np.uint8)
    return np.concatenate(sum(([sep, im] for im in images[1:]), [images[0]]), axis=0)


def label_image(rgb8, lines, height=44):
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
