"""The notebook's click tool (matplotlib + ipympl) and the mapping from canvas positions to image pixels.

Between a mouse click and the pixel written to the click file sit the canvas (browser) coordinates, the
figure's margins, the axes' limits (zoom) and the image's half-pixel convention. ``canvas_to_image`` and
``image_to_canvas`` are that chain and its inverse; the tool maps every event through it, and the browser test
aims its clicks with the inverse.

Conventions: canvas positions are in figure pixels from the canvas's top-left corner, x right, y down (what the
browser reports, times the figure's pixels per CSS pixel). Image pixels are OpenCV's: (u, v) = (right, down),
integer coordinates at pixel centres, so pixel (0, 0) covers [-0.5, 0.5] x [-0.5, 0.5].
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

__all__ = ["canvas_to_image", "image_to_canvas", "ClickTool"]


def _image_transform(ax):
    """The image drawn on ``ax``: (display -> data transform, extent (left, right, bottom, top), (W, H))."""
    if not ax.images:
        raise ValueError("the axes show no image")
    ax.apply_aspect()  # the layout a draw would give (an image just shown changes the aspect before it is drawn)
    im = ax.images[-1]
    h, w = im.get_array().shape[:2]
    return ax.transData, im.get_extent(), (w, h)


def canvas_to_image(ax, xy_canvas) -> np.ndarray:
    """Canvas positions (N, 2) figure px (top-left origin, y down) -> image pixels (u, v) (N, 2) of ``ax``'s image.

    Works at any figure size, margins and axes limits (zoom, pan), and for any ``imshow`` extent.
    """
    xy = np.asarray(xy_canvas, float).reshape(-1, 2)
    trans, (left, right, bottom, top), (w, h) = _image_transform(ax)
    display = np.c_[xy[:, 0], ax.figure.bbox.height - xy[:, 1]]  # matplotlib's display y points up
    x, y = trans.inverted().transform(display).T
    # extent spans the outer edges of the pixels, so the centres sit half a pixel inside
    return np.c_[(x - left) / (right - left) * w - 0.5, (y - top) / (bottom - top) * h - 0.5]


def image_to_canvas(ax, uv) -> np.ndarray:
    """Image pixels (u, v) (N, 2) -> canvas positions (N, 2) figure px (top-left origin, y down); inverse of above."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    trans, (left, right, bottom, top), (w, h) = _image_transform(ax)
    x = left + (uv[:, 0] + 0.5) / w * (right - left)
    y = top + (uv[:, 1] + 0.5) / h * (bottom - top)
    display = trans.transform(np.c_[x, y])
    return np.c_[display[:, 0], ax.figure.bbox.height - display[:, 1]]


class ClickTool:
    """Click keypoints frame by frame into a ``ClickSession`` (``helpers.labeling.ClickSession``).

    Mouse: left click = the asked keypoint, right click = not visible (skipped). Keys: ``u`` undo, ``s`` save to
    ``out_path``; an existing file is kept unless ``overwrite`` or a second ``S`` (shift+s) asks to replace it.
    Every refusal (a click outside the image, nothing to save, an existing file) is said in the figure's title.

    ``images`` maps a frame id to its RGB image (H, W, 3); ``names`` are the keypoint names by index. The image is
    shown at ``scale`` screen pixels per image pixel (>= 1, so every pixel can be hit with a mouse). In JupyterLab
    run ``%matplotlib widget`` first.
    """

    def __init__(self, session, images: Callable[[int], np.ndarray], out_path, names: Sequence[str] | None = None,
                 scale: float = 1.25, overwrite: bool = False, dpi: float = 100.0):
        import matplotlib.pyplot as plt

        self.session = session
        self.images = images
        self.out_path = Path(out_path)
        self.names = names
        self.overwrite = overwrite
        self.message = ""
        self.saved: Path | None = None
        w, h = session.image_size if session.image_size else np.asarray(images(session.frames[0])).shape[1::-1]
        margin, title = 10, 40  # px around the image, and above it for the title
        fw, fh = w * scale + 2 * margin, h * scale + margin + title
        self.fig = plt.figure(figsize=(fw / dpi, fh / dpi), dpi=dpi)
        self.ax = self.fig.add_axes([margin / fw, margin / fh, w * scale / fw, h * scale / fh])
        self._frame_shown = None
        manager = self.fig.canvas.manager
        if manager is not None and getattr(manager, "key_press_handler_id", None) is not None:
            # matplotlib's own keys ('s' opens a save-figure dialog, 'q' closes, 'l' log scale) would fire too
            self.fig.canvas.mpl_disconnect(manager.key_press_handler_id)
        self.fig.canvas.mpl_connect("button_press_event", self.on_click)
        self.fig.canvas.mpl_connect("key_press_event", self.on_key)
        self.show()

    # -- drawing
    def title(self) -> str:
        s = self.session
        if s.done:
            text = "all keypoints done: press 's' to save, 'u' to undo"
        else:
            f, k = s.current
            name = f" ({self.names[k]})" if self.names is not None else ""
            text = f"frame {f}: click keypoint {k}{name}; right click if hidden, 'u' undo, 's' save"
        return f"{self.message}\n{text}" if self.message else text

    def show(self):
        s = self.session
        f = s.current[0] if not s.done else s.frames[-1]
        if f != self._frame_shown:  # keep the axes (and any zoom) while the frame stays the same
            for artist in list(self.ax.images):
                artist.remove()
            self.ax.imshow(np.asarray(self.images(f)))
            self.ax.set_axis_off()
            self._frame_shown = f
        for artist in list(self.ax.collections) + list(self.ax.texts):
            artist.remove()
        done = s.clicks.get(f, {})
        if done:
            from .figures import draw_keypoints

            draw_keypoints(self.ax, np.array(list(done.values())), names=list(done))
        self.ax.set_title(self.title(), fontsize=9)
        self.fig.canvas.draw_idle()

    # -- events
    def on_click(self, event):
        toolbar = getattr(self.fig.canvas, "toolbar", None)
        if toolbar is not None and getattr(toolbar, "mode", ""):
            return  # the toolbar's zoom/pan owns the mouse
        self.message = ""
        if self.session.done:
            self.message = "every keypoint is done: 's' saves, 'u' undoes"
        elif event.button == 3:
            self.session.skip()
        elif event.button == 1:
            u, v = canvas_to_image(self.ax, [[event.x, self.fig.bbox.height - event.y]])[0]
            try:
                self.session.click(u, v)
            except ValueError as e:  # outside the image
                self.message = f"ignored: {e}"
        self.show()

    def on_key(self, event):
        self.message = ""
        if event.key == "u":
            self.session.undo()
        elif event.key in ("s", "S"):
            self.save(overwrite=self.overwrite or event.key == "S")
        self.show()

    def save(self, overwrite: bool = False) -> Path | None:
        """Write the click file; returns its path, or None with the reason in the title."""
        try:
            self.saved = self.session.save(self.out_path, overwrite=overwrite)
        except FileExistsError:
            self.message = f"not saved: {self.out_path.name} exists; press 'S' (shift+s) to replace it"
            return None
        except ValueError as e:  # nothing clicked
            self.message = f"not saved: {e}"
            return None
        self.message = f"saved {self.session.to_clicks().n_clicks()} clicks to {self.saved}"
        return self.saved

