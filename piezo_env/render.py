"""Rendering of one motor (rgb_array frames and the optional pygame window of 'human').

The frame, 480 x 320, numpy drawing plus matplotlib's bundled DejaVu Sans Mono for the text
(through its FreeType wrapper, no figure: about 1 ms a frame):

* a text panel on top: simulated time [ms], rod velocity [mm/s] and displacement since
  reset [um], the hanging weight L0 [N] and the task direction (lift: +x, lower: -x);
* the drive rod (grey), its tick marks moving with the rod position (1 um -> 2 px,
  wrapping), an arrow on it for the task direction;
* the hanging weight: a string from the rod's left end over a pulley to a block (size ~ L0)
  with a downward arrow ``g`` for gravity: the weight pulls the rod toward -x;
* the four legs standing under the rod, each drawn as its two stacks (upper electrode left,
  lower right) with a dark outline, filled by their voltage (pale grey 0 V -> blue at
  voltage_max; the scale bar on the right); the leg bends by the tip's transverse
  displacement and stretches by the axial one (1 um -> 20 px);
* the tips: red while pressing on the rod (normal force > 0.1 N), grey otherwise;
* under each leg two bars: its upper (U) and lower (L) electrode voltages.

``render_speed`` (a front-end keyword: simulated seconds shown per real second) picks
which steps are frames (see :class:`piezo_env.inputs.FrameClock`); the 'human' window plays
them at ``render_fps``, so it shows real motion slowed down 1 / render_speed times.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["TIP_SCALE", "ROD_SCALE", "LEG_X", "PULLEY", "BG", "INK", "OUTLINE", "V0_COLOR",
    "VMAX_COLOR", "render_frame", "HumanWindow", "require_pygame"]

WIDTH, HEIGHT = 480, 320
TIP_SCALE = 2.0e7  # px per m of tip displacement (1 um -> 20 px)
ROD_SCALE = 2.0e6  # px per m of rod travel (1 um -> 2 px)
LEG_X = (130, 215, 300, 385)
BASE_Y, TIP_Y = 262, 112
ROD_Y0, ROD_Y1 = 72, 100
ROD_X0, ROD_X1 = 70, 470
PULLEY = (40, 86)
BG = (255, 255, 255)
INK = (30, 30, 30)
OUTLINE = (50, 50, 60)
V0_COLOR = np.array([228.0, 228.0, 232.0])  # stack at 0 V: pale grey, visible on white
VMAX_COLOR = np.array([25.0, 80.0, 230.0])  # stack at voltage_max


def _rect(img, x0, y0, x1, y1, color):
    x0, x1 = sorted((int(round(x0)), int(round(x1))))
    y0, y1 = sorted((int(round(y0)), int(round(y1))))
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, img.shape[1]), min(y1, img.shape[0])
    if x1 > x0 and y1 > y0:
        img[y0:y1, x0:x1] = color


def _curve(img, xs, ys, half, color):
    """A thick polyline: squares of side 2 half + 1 centred on the points (x, y)."""
    h, w = img.shape[:2]
    x0 = np.clip(np.rint(xs - half).astype(int), 0, w)
    x1 = np.clip(np.rint(xs + half + 1).astype(int), 0, w)
    y0 = np.clip(np.rint(ys - half).astype(int), 0, h)
    y1 = np.clip(np.rint(ys + half + 1).astype(int), 0, h)
    for a, b, c, d in zip(x0.tolist(), y0.tolist(), x1.tolist(), y1.tolist(), strict=True):
        img[b:d, a:c] = color


def _line(img, x0, y0, x1, y1, color, width=2):
    n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
    xs, ys = np.linspace(x0, x1, n), np.linspace(y0, y1, n)
    h = width / 2
    for x, y in zip(xs, ys, strict=True):
        _rect(img, x - h, y - h, x + h, y + h, color)


def _arrow(img, x0, y0, x1, y1, color, head=7, width=3):
    """A straight arrow from (x0, y0) to the tip (x1, y1)."""
    _line(img, x0, y0, x1, y1, color, width)
    d = np.array([x1 - x0, y1 - y0], float)
    d /= max(np.hypot(*d), 1e-9)
    n = np.array([-d[1], d[0]])
    for s in np.linspace(0.0, 1.0, head * 2):  # filled triangular head
        base = np.array([x1, y1]) - d * head * s
        a = base + n * head * 0.6 * s
        b = base - n * head * 0.6 * s
        _line(img, a[0], a[1], b[0], b[1], color, 2)


def _disc(img, cx, cy, r, color):
    y0, x0 = max(cy - r, 0), max(cx - r, 0)
    yy, xx = np.ogrid[y0:cy + r + 1, x0:cx + r + 1]
    sub = img[y0:cy + r + 1, x0:cx + r + 1]
    sub[(xx - cx) ** 2 + (yy - cy) ** 2 <= r * r] = color


def _shade(v, vmax) -> np.ndarray:
    f = float(np.clip(v / vmax, 0.0, 1.0)) if vmax > 0 else 0.0
    return (V0_COLOR * (1 - f) + VMAX_COLOR * f).astype(np.uint8)


@lru_cache(maxsize=1)
def _font():
    from matplotlib import font_manager, ft2font

    path = font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans Mono"))
    font = ft2font.FT2Font(path)
    return font


@lru_cache(maxsize=256)
def _text_mask(text: str, size: float) -> tuple[np.ndarray, int]:
    """Antialiased coverage (h, w) in [0, 1] of ``text`` and its descent [px]."""
    font = _font()
    font.set_size(size, 96)
    font.set_text(text, 0.0)
    font.draw_glyphs_to_bitmap(antialiased=True)
    mask = np.asarray(font.get_image(), dtype=np.float32) / 255.0
    return mask, int(round(font.get_descent() / 64.0))


def _text(img, x, baseline, text, size=9.0, color=INK):
    """Draw ``text`` with its left end at x and its baseline at y = baseline."""
    mask, descent = _text_mask(text, size)
    h, w = mask.shape
    y0 = int(baseline) - (h - descent)
    x0 = int(x)
    ys, xs = slice(max(y0, 0), min(y0 + h, img.shape[0])), slice(max(x0, 0),
                                                                  min(x0 + w, img.shape[1]))
    m = mask[ys.start - y0:ys.stop - y0, xs.start - x0:xs.stop - x0, None]
    if m.size:
        region = img[ys, xs].astype(np.float32)
        img[ys, xs] = (region * (1 - m) + np.asarray(color, np.float32) * m).astype(np.uint8)


def render_frame(core, i: int) -> np.ndarray:
    """The frame of motor ``i`` of a :class:`~piezo_env.core.PiezoLegsCore`, (H, W, 3) uint8."""
    cfg = core.config
    img = np.full((HEIGHT, WIDTH, 3), BG, dtype=np.uint8)
    vmax = max(abs(cfg.voltage_max), abs(cfg.voltage_min), 1e-9)
    volts = core.electrode_voltages()[i]
    tip = core.tip[i]
    normal = core.normal[i]
    rod_x = float(core.state.rod_x[i])
    rod_v = float(core.state.rod_v[i])
    load = float(core.cond.load[i])
    t = float(core.t[i])
    lift = cfg.direction == "lift"
    # text panel
    _text(img, 8, 18, f"t = {t * 1e3:.3f} ms   v = {rod_v * 1e3:+.2f} mm/s   "
                      f"x = {rod_x * 1e6:+.2f} um", 9.5)
    task = "lift (+x, weight up)" if lift else "lower (-x, weight down)"
    _text(img, 8, 38, f"L0 = {load:.2f} N   task: {task}", 9.5)
    _rect(img, 0, 48, WIDTH, 49, (200, 200, 200))
    # rod, its moving tick marks and the task direction
    _rect(img, ROD_X0, ROD_Y0, ROD_X1, ROD_Y1, (175, 175, 175))
    shift = (rod_x * ROD_SCALE) % 40.0
    for x in np.arange(ROD_X0 + shift, ROD_X1, 40.0):
        _rect(img, x, ROD_Y0, x + 3, ROD_Y1, (90, 90, 90))
    ax0, ax1 = (400, 455) if lift else (455, 400)
    _arrow(img, ax0, 60, ax1, 60, (20, 140, 60), head=7, width=3)
    _text(img, 356, 64, "task", 8.0, (20, 140, 60))
    # the hanging weight: string over the pulley, block, gravity arrow
    px, py = PULLEY
    _rect(img, px, ROD_Y0 + 12, ROD_X0, ROD_Y0 + 14, INK)  # string to the rod's end
    _disc(img, px, py, 10, (120, 120, 120))
    _disc(img, px, py, 3, INK)
    side = 10 + 22 * min(load / 6.0, 1.5)
    top = 150
    _rect(img, px - 11, py, px - 9, top, INK)  # string down to the weight
    wx = px - 10
    _rect(img, wx - side / 2, top, wx + side / 2, top + side, (60, 60, 60))
    _text(img, 2, top - 6, "L0", 8.0)
    gy = top + side + 4
    _arrow(img, wx, gy, wx, gy + 34, (200, 40, 40), head=7, width=3)
    _text(img, wx + 6, gy + 28, "g", 10.0, (200, 40, 40))
    # legs
    s = np.linspace(0.0, 1.0, 90)
    for k, xc in enumerate(LEG_X):
        axial, trans = tip[k] * TIP_SCALE
        length = (BASE_Y - TIP_Y) + axial
        xs = xc + trans * s**2
        ys = BASE_Y - length * s
        for side_off in (-7, 7):
            _curve(img, xs + side_off, ys, 6, OUTLINE)
        for side_off, e in ((-7, 2 * k), (7, 2 * k + 1)):
            _curve(img, xs + side_off, ys, 5, _shade(volts[e], vmax))
        color = (210, 30, 30) if normal[k] > 0.1 else (120, 120, 120)
        _rect(img, xs[-1] - 10, ys[-1] - 7, xs[-1] + 10, ys[-1] + 2, color)
        # base block and voltage bars
        _rect(img, xc - 18, BASE_Y, xc + 18, BASE_Y + 8, (90, 90, 90))
        _text(img, xc - 26, BASE_Y + 22, f"{k + 1}", 8.0)
        for j, e in enumerate((2 * k, 2 * k + 1)):
            h = 36.0 * float(np.clip(volts[e] / vmax, 0.0, 1.0))
            x0 = xc - 14 + 15 * j
            _rect(img, x0 - 1, 315 - 37, x0 + 13, 316, OUTLINE)
            _rect(img, x0, 315 - 36, x0 + 12, 315, (238, 238, 242))
            _rect(img, x0, 315 - h, x0 + 12, 315, _shade(volts[e], vmax))
            _text(img, x0 + 3, 315 - 38, "UL"[j], 6.5)
    # voltage colour scale
    for j in range(100):
        _rect(img, 455, 250 - j, 470, 251 - j, _shade(vmax * j / 99, vmax))
    _rect(img, 454, 150, 455, 251, OUTLINE)
    _rect(img, 470, 150, 471, 251, OUTLINE)
    _text(img, 438, 145, f"{cfg.voltage_max:g} V", 7.0)
    _text(img, 447, 264, "0 V", 7.0)
    return img


class HumanWindow:
    """The 'human' render mode's pygame window (pygame is imported lazily, only here)."""

    def __init__(self, fps: float, title: str = "PiezoLegs"):
        self.pygame = require_pygame()
        self.fps = fps
        self.title = title
        self.window = None
        self.clock = None

    def show(self, frame: np.ndarray) -> None:
        pg = self.pygame
        if self.window is None:
            pg.init()
            pg.display.init()
            pg.display.set_caption(self.title)
            self.window = pg.display.set_mode((frame.shape[1], frame.shape[0]))
            self.clock = pg.time.Clock()
        surf = pg.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
        self.window.blit(surf, (0, 0))
        pg.event.pump()
        pg.display.flip()
        self.clock.tick(self.fps)

    def close(self) -> None:
        if self.window is not None:
            self.pygame.display.quit()
            self.pygame.quit()
            self.window = None


def require_pygame():
    """Import pygame for render_mode='human'; missing: a clear error naming the install."""
    try:
        import pygame
    except ImportError as e:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            "render_mode='human' needs pygame, which is not installed: run "
            "`pip install pygame` (or use render_mode='rgb_array')"
        ) from e
    return pygame
