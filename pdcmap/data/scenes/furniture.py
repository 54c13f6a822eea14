"""Furniture built from primitives (all dimensions in metres; local frame of ``_Piece``).

Each function adds one piece (or, :func:`chairs_around_table`, one set of pieces)
through a :class:`~pdcmap.data.scenes.mesh._Piece` that fixes where it stands and
which way its front (+y local) faces.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from pdcmap.data.scenes.mesh import _Piece
from pdcmap.data.scenes.types import Material


def table(p: _Piece, w, d, h, top, legs, glass_top: Material | None = None, round_legs=False) -> None:
    t = 0.03 if glass_top is None else 0.012
    p.box(0, 0, h - t, w, d, t, glass_top or top)
    lw = 0.045
    for sx in (-1, 1):
        for sy in (-1, 1):
            lx, ly = sx * (w / 2 - 0.06), sy * (d / 2 - 0.06)
            if round_legs:
                p.cyl(lx, ly, 0, lw / 2, h - t, legs, segments=8)
            else:
                p.box(lx, ly, 0, lw, lw, h - t, legs)
    if glass_top is not None:  # frame under the glass
        p.box(0, d / 2 - 0.05, h - t - 0.04, w - 0.1, 0.03, 0.04, legs)
        p.box(0, -d / 2 + 0.05, h - t - 0.04, w - 0.1, 0.03, 0.04, legs)


def chair(p: _Piece, seat, frame, w=0.45, seat_h=0.46, back_h=0.88) -> None:
    d = w
    p.box(0, 0, seat_h - 0.04, w, d, 0.04, seat)
    for sx in (-1, 1):
        for sy in (-1, 1):
            p.box(sx * (w / 2 - 0.03), sy * (d / 2 - 0.03), 0, 0.03, 0.03, seat_h - 0.04, frame)
    p.box(0, -d / 2 + 0.02, seat_h, w, 0.03, back_h - seat_h, seat)


def chairs_around_table(p: _Piece, table_w: float, offset: float, seat: Material | Callable[[], Material],
                        frame: Material | Callable[[], Material], per_side: int = 1,
                        rng: np.random.Generator | None = None, keep: float = 1.0, shift: float = 0.0,
                        turn: float = 0.0) -> None:
    """Chairs on both long sides of a table, facing it.

    Parameters
    ----------
    p : _Piece
        The table's piece: chairs stand on its local -y and +y sides.
    table_w : float
        Table width in metres (local x); the ``per_side`` chairs of a side are spaced
        evenly along it.
    offset : float
        Distance in metres from the table's centre line to each chair's centre (local y).
    seat, frame : Material, or callable returning one
        Chair materials; a callable (such as ``Palette.fabric``) is called once per chair,
        so every chair gets its own material.
    per_side : int
        Chairs on each side.
    rng : numpy.random.Generator, optional
        Draws, per chair in this order, whether it is there (``keep``), its shift along
        the table (``shift``) and its turn (``turn``); needed when any of them is used.
    keep : float
        Probability that each chair is there (1: every chair, no draw).
    shift : float
        Chairs move along the table by a uniform amount in ``[-shift, shift]`` metres.
    turn : float
        Chairs turn about z by a uniform angle in ``[-turn, turn]`` radians.
    """
    for side in (-1, 1):
        for i in range(per_side):
            if keep < 1.0 and not rng.random() < keep:
                continue
            lx = -table_w / 2 + (i + 0.5) * table_w / per_side
            if shift:
                lx = lx + float(rng.uniform(-shift, shift))
            pos = p._world(lx, side * offset)
            yaw = p.yaw + (0 if side < 0 else math.pi)
            if turn:
                yaw = yaw + float(rng.uniform(-turn, turn))
            chair(_Piece(p.b, pos[0], pos[1], yaw), seat() if callable(seat) else seat,
                  frame() if callable(frame) else frame)


def office_chair(p: _Piece, seat, frame) -> None:
    p.cyl(0, 0, 0, 0.3, 0.05, frame, segments=10)
    p.cyl(0, 0, 0.05, 0.03, 0.38, frame, segments=8)
    p.box(0, 0, 0.43, 0.5, 0.48, 0.07, seat)
    p.box(0, -0.22, 0.55, 0.46, 0.06, 0.5, seat)


def shelf(p: _Piece, w, d, h, body, books: Material | None, boards: int | None = None, rng=None) -> None:
    t = 0.02
    p.box(-w / 2 + t / 2, 0, 0, t, d, h, body)
    p.box(w / 2 - t / 2, 0, 0, t, d, h, body)
    p.box(0, -d / 2 + 0.005, 0, w - 2 * t, 0.01, h, body)
    n = boards or max(3, int(h / 0.38))
    pitch = (h - t) / n
    for i in range(n + 1):
        p.box(0, 0, i * pitch, w - 2 * t, d, t, body)
        if books is not None and i < n and (rng is None or rng.random() < 0.8):
            bh = pitch * 0.85
            bw = (w - 2 * t) * (0.5 + 0.5 * (rng.random() if rng is not None else 1.0))
            p.box(-(w - 2 * t - bw) / 2, 0.01, i * pitch + t, bw, d * 0.8, bh - t, books)


def cabinet(p: _Piece, w, d, h, body, handle, doors: int = 2, z0: float = 0.0) -> None:
    p.box(0, 0, z0, w, d, h, body)
    for i in range(doors):
        cx = -w / 2 + (i + 0.5) * w / doors
        p.box(cx, d / 2 + 0.005, z0 + 0.02, w / doors - 0.01, 0.012, h - 0.04, body, obstacle=False)
        hx = cx + (0.35 if i % 2 == 0 else -0.35) * w / doors
        p.box(hx, d / 2 + 0.02, z0 + h * 0.45, 0.015, 0.02, 0.12, handle, obstacle=False)


def bed(p: _Piece, w, l, frame, mattress, bedding, pillow) -> None:
    # Headboard against the wall at local y = -l/2; the bed extends along +y.
    p.box(0, 0, 0, w, l, 0.3, frame)
    p.box(0, 0.02, 0.3, w - 0.04, l - 0.06, 0.2, mattress)
    p.box(0, 0.22, 0.5, w - 0.02, l - 0.5, 0.05, bedding)
    p.box(0, -l / 2 + 0.03, 0, w + 0.04, 0.06, 1.0, frame)
    n_pillows = 2 if w > 1.2 else 1
    for i in range(n_pillows):
        px = -w / 2 + (i + 0.5) * w / n_pillows
        p.box(px, -l / 2 + 0.3, 0.5, w / n_pillows - 0.12, 0.4, 0.12, pillow)


def sofa(p: _Piece, w, d, cover, feet) -> None:
    p.box(0, 0, 0.08, w, d, 0.3, cover)
    for sx in (-1, 1):
        for sy in (-1, 1):
            p.box(sx * (w / 2 - 0.06), sy * (d / 2 - 0.06), 0, 0.05, 0.05, 0.08, feet)
    p.box(0, -d / 2 + 0.1, 0.38, w, 0.2, 0.45, cover)
    p.box(-w / 2 + 0.1, 0.05, 0.38, 0.2, d - 0.1, 0.22, cover)
    p.box(w / 2 - 0.1, 0.05, 0.38, 0.2, d - 0.1, 0.22, cover)
    n = 2 if w < 1.9 else 3
    inner = w - 0.4
    for i in range(n):
        p.box(-inner / 2 + (i + 0.5) * inner / n, 0.1, 0.38, inner / n - 0.02, d - 0.35, 0.1, cover)


def monitor(p: _Piece, x, y, z, w, screen, body) -> None:
    p.box(x, y, z, 0.2, 0.15, 0.01, body)
    p.box(x, y - 0.03, z, 0.04, 0.03, 0.25, body)
    p.box(x, y, z + 0.12, w, 0.03, w * 0.58, body)
    p.box(x, y + 0.017, z + 0.135, w - 0.03, 0.004, w * 0.58 - 0.03, screen, obstacle=False)


def plant(p: _Piece, pot, leaves, h=1.0) -> None:
    p.cyl(0, 0, 0, 0.18, 0.35, pot, segments=12)
    p.cyl(0, 0, 0.35, 0.3, h * 0.45, leaves, segments=10)
    p.cyl(0, 0, 0.35 + h * 0.45, 0.22, h * 0.3, leaves, segments=8)


def floor_lamp(p: _Piece, pole, shade) -> None:
    p.cyl(0, 0, 0, 0.15, 0.03, pole, segments=10)
    p.cyl(0, 0, 0.03, 0.015, 1.45, pole, segments=6)
    p.cyl(0, 0, 1.35, 0.2, 0.3, shade, segments=14)


def kitchen_run(p: _Piece, w, body, top, handle, oven: Material | None, sink: Material | None, rng) -> None:
    d, h = 0.6, 0.88
    p.box(0, 0, 0.1, w, d - 0.05, h - 0.1, body)
    p.box(0, -0.025, 0, w, d - 0.1, 0.1, handle)  # plinth
    p.box(0, 0.01, h, w, d + 0.02, 0.04, top)
    n = max(1, int(round(w / 0.6)))
    for i in range(n):
        cx = -w / 2 + (i + 0.5) * w / n
        p.box(cx, d / 2 - 0.02, 0.12, w / n - 0.01, 0.012, h - 0.14, body, obstacle=False)
        p.box(cx, d / 2 - 0.005, h - 0.12, 0.14, 0.015, 0.015, handle, obstacle=False)
    if oven is not None and n >= 2:
        cx = -w / 2 + (int(rng.integers(n)) + 0.5) * w / n
        p.box(cx, d / 2 - 0.01, 0.2, w / n - 0.06, 0.01, 0.5, oven, obstacle=False)
        p.box(cx, 0, h + 0.04, w / n - 0.1, 0.5, 0.01, oven, obstacle=False)
    if sink is not None and w >= 1.2:
        p.box(-w / 2 + 0.6, 0.02, h + 0.04, 0.5, 0.4, 0.012, sink, obstacle=False)
        p.cyl(-w / 2 + 0.6, -0.22, h + 0.04, 0.015, 0.3, sink, obstacle=False, segments=8)
