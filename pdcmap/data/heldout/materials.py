"""The held-out style's materials: its own colour statistics, textures and sensor flags.

:class:`HeldoutMaterial` is a :class:`~pdcmap.data.scenes.Material` that names one of
the style's own textures (:mod:`pdcmap.data.heldout.textures`); the base class's
``pattern`` stays ``plain`` and is not used (the style's renderer replaces the
textures). :class:`HeldoutPalette` draws them.

Colour rules (unlike the training palette's short lists of light pastels jittered by a
few per cent): colours are drawn in HSV, walls from three regimes (pale neutrals, bold
accent colours, dark greys), floors darker on average, furniture from saturated
powder-coat and stained-wood ranges. Sensor-relevant surfaces also follow their own
rules: dark floors (polished black stone, rubber, dark epoxy), glossy lacquer panels
flagged specular, stainless steel with a faint reflection, and tinted glass with a
wider opacity range.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

from pdcmap.data.heldout.textures import heldout_texture, heldout_tile_m
from pdcmap.data.scenes import Material


@dataclass(frozen=True)
class HeldoutMaterial(Material):
    """A material of the held-out style.

    Attributes
    ----------
    texture : str
        One of the patterns of :mod:`pdcmap.data.heldout.textures`; ``pattern_scale``
        (metres) sizes it.
    """

    texture: str = "mottled"

    def to_dict(self) -> dict:
        d = super().to_dict()
        d["pattern"] = self.texture
        return d

    def albedo_texture(self) -> np.ndarray:
        """The tileable texture, (256, 256, 3) float32 linear albedo."""
        return heldout_texture(self.texture, self.color, self.color2, self.pattern_scale, self.texture_seed)

    @property
    def tile_m(self) -> float:
        """Edge in metres of the texture's repeating square."""
        return heldout_tile_m(self.texture, self.pattern_scale)


def _hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    return tuple(float(c) for c in colorsys.hsv_to_rgb(h % 1.0, float(np.clip(s, 0, 1)), float(np.clip(v, 0, 1))))


class HeldoutPalette:
    """Seeded factory of :class:`HeldoutMaterial`; every material gets a unique name."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self._count = 0

    def _new(self, kind: str, **kw) -> HeldoutMaterial:
        self._count += 1
        return HeldoutMaterial(name=f"h_{kind}_{self._count}", texture_seed=int(self.rng.integers(0, 2**31 - 1)), **kw)

    def _u(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def _shade(self, c, f: float) -> tuple[float, float, float]:
        return tuple(float(np.clip(x * f, 0, 1)) for x in c)

    # ---- walls ---------------------------------------------------------------------------

    def wall(self) -> HeldoutMaterial:
        """Walls: pale neutral (55 %), bold accent (30 %) or dark grey (15 %), in one of
        several textures."""
        r = self.rng.random()
        if r < 0.55:
            c = _hsv(self._u(0, 1), self._u(0.02, 0.12), self._u(0.7, 0.92))
        elif r < 0.85:
            c = _hsv(self._u(0, 1), self._u(0.35, 0.7), self._u(0.35, 0.75))
        else:
            c = _hsv(self._u(0, 1), self._u(0.0, 0.1), self._u(0.18, 0.32))
        kind = self.rng.choice(["mottled", "mottled", "formwork", "slats", "corrugated"])
        if kind == "formwork":
            g = self._u(0.5, 0.72)
            return self._new("formwork", color=(g, g * 0.99, g * 0.97), color2=(0.12, 0.12, 0.12), texture="formwork",
                             pattern_scale=self._u(0.5, 0.75))
        if kind == "slats":
            wood = _hsv(self._u(0.05, 0.1), self._u(0.35, 0.6), self._u(0.35, 0.7))
            return self._new("slats", color=wood, color2=self._shade(wood, 0.75), texture="slats",
                             pattern_scale=self._u(0.12, 0.2), specular_strength=0.1, shininess=30.0)
        if kind == "corrugated":
            return self._new("corrugated", color=c, color2=self._shade(c, 0.6), texture="corrugated",
                             pattern_scale=self._u(0.1, 0.18), specular_strength=0.25, shininess=25.0)
        return self._new("plaster", color=c, color2=self._shade(c, 0.85), texture="mottled", pattern_scale=1.0)

    def glossy_panel(self) -> HeldoutMaterial:
        """Lacquered wall / counter panels: strong highlights, flagged specular (IR lost)."""
        dark = self.rng.random() < 0.5
        c = _hsv(self._u(0, 1), self._u(0.1, 0.6), self._u(0.05, 0.15) if dark else self._u(0.5, 0.85))
        return self._new("lacquer", color=c, texture="mottled", pattern_scale=1.0, specular=True, dark=dark,
                         specular_strength=0.75, shininess=150.0)

    # ---- floors and ceilings --------------------------------------------------------------

    def floor(self, dark_probability: float = 0.3) -> HeldoutMaterial:
        """Floors: dark (``dark_probability``: black stone, rubber or dark epoxy) or
        terrazzo, hexagon tiles, parquet, carpet tiles, light epoxy."""
        if self.rng.random() < dark_probability:
            k = self.rng.choice(["stone", "rubber", "epoxy"])
            if k == "stone":
                c = _hsv(self._u(0, 1), self._u(0, 0.1), self._u(0.04, 0.1))
                return self._new("black_stone", color=c, color2=self._shade(c, 2.5), texture="terrazzo",
                                 pattern_scale=0.02, dark=True, specular=True, specular_strength=0.7,
                                 shininess=120.0)
            if k == "rubber":
                c = _hsv(self._u(0, 1), self._u(0.0, 0.2), self._u(0.06, 0.13))
                return self._new("rubber", color=c, color2=_hsv(self._u(0, 1), 0.5, 0.6), texture="speckle",
                                 pattern_scale=0.02, dark=True)
            c = _hsv(self._u(0, 1), self._u(0.1, 0.4), self._u(0.08, 0.16))
            return self._new("dark_epoxy", color=c, texture="mottled", pattern_scale=1.0, dark=True, specular=True,
                             specular_strength=0.6, shininess=90.0)
        k = self.rng.choice(["terrazzo", "hexagon", "basketweave", "carpet_tiles", "epoxy"])
        if k == "terrazzo":
            c = _hsv(self._u(0, 1), self._u(0.02, 0.15), self._u(0.55, 0.85))
            return self._new("terrazzo", color=c, color2=_hsv(self._u(0, 1), self._u(0.2, 0.6), self._u(0.3, 0.7)),
                             texture="terrazzo", pattern_scale=0.02, specular_strength=0.3, shininess=70.0)
        if k == "hexagon":
            c = _hsv(self._u(0, 1), self._u(0.05, 0.45), self._u(0.45, 0.85))
            return self._new("hex_tiles", color=c, color2=self._shade(c, 0.6), texture="hexagon",
                             pattern_scale=self._u(0.12, 0.3), specular_strength=0.2, shininess=60.0)
        if k == "basketweave":
            c = _hsv(self._u(0.05, 0.11), self._u(0.3, 0.65), self._u(0.35, 0.75))
            return self._new("parquet", color=c, color2=self._shade(c, 0.7), texture="basketweave",
                             pattern_scale=self._u(0.3, 0.5), specular_strength=0.15, shininess=40.0)
        if k == "carpet_tiles":
            c = _hsv(self._u(0, 1), self._u(0.05, 0.4), self._u(0.2, 0.5))
            return self._new("carpet_tiles", color=c, color2=self._shade(c, 0.6), texture="carpet_tiles",
                             pattern_scale=0.5)
        c = _hsv(self._u(0, 1), self._u(0.1, 0.5), self._u(0.4, 0.7))
        glossy = self.rng.random() < 0.5
        return self._new("epoxy", color=c, color2=self._shade(c, 0.8), texture="mottled", pattern_scale=1.0,
                         specular=glossy, specular_strength=0.55 if glossy else 0.15, shininess=90.0)

    def ceiling(self) -> HeldoutMaterial:
        """Ceilings: suspended grid tiles, timber boards, or mottled plaster / concrete."""
        k = self.rng.choice(["grid", "slats", "mottled"])
        if k == "grid":
            c = _hsv(self._u(0, 1), self._u(0, 0.05), self._u(0.8, 0.92))
            return self._new("ceiling_grid", color=c, color2=self._shade(c, 0.55), texture="grid",
                             pattern_scale=self._u(0.55, 0.65))
        if k == "slats":
            c = _hsv(self._u(0.06, 0.1), self._u(0.3, 0.5), self._u(0.45, 0.7))
            return self._new("ceiling_boards", color=c, color2=self._shade(c, 0.8), texture="slats",
                             pattern_scale=self._u(0.14, 0.22))
        c = _hsv(self._u(0, 1), self._u(0, 0.08), self._u(0.55, 0.85))
        return self._new("ceiling_plaster", color=c, color2=self._shade(c, 0.85), texture="mottled",
                         pattern_scale=1.0)

    # ---- furniture and fittings -----------------------------------------------------------

    def powder_coat(self) -> HeldoutMaterial:
        c = _hsv(self._u(0, 1), self._u(0.5, 0.9), self._u(0.45, 0.85))
        return self._new("powder_coat", color=c, texture="mottled", pattern_scale=1.0, specular_strength=0.3,
                         shininess=45.0)

    def plywood(self) -> HeldoutMaterial:
        c = _hsv(self._u(0.07, 0.11), self._u(0.3, 0.5), self._u(0.55, 0.8))
        return self._new("plywood", color=c, color2=self._shade(c, 0.8), texture="slats",
                         pattern_scale=self._u(0.15, 0.3))

    def stainless(self) -> HeldoutMaterial:
        """Brushed steel: highlights, a faint reflection, lost by the IR sensor."""
        g = self._u(0.55, 0.75)
        return self._new("stainless", color=(g, g, g * 1.02), color2=(g * 0.9, g * 0.9, g * 0.92), texture="mottled",
                         pattern_scale=1.0, specular=True, specular_strength=0.8, shininess=90.0,
                         reflectivity=self._u(0.15, 0.35))

    def black_steel(self) -> HeldoutMaterial:
        return self._new("black_steel", color=_hsv(0, 0, self._u(0.04, 0.08)), texture="mottled", pattern_scale=1.0,
                         dark=True, specular_strength=0.3, shininess=40.0)

    def felt(self) -> HeldoutMaterial:
        c = _hsv(self._u(0, 1), self._u(0.2, 0.6), self._u(0.3, 0.7))
        return self._new("felt", color=c, color2=self._shade(c, 0.8), texture="speckle", pattern_scale=0.02)

    def cardboard(self) -> HeldoutMaterial:
        c = _hsv(self._u(0.07, 0.1), self._u(0.45, 0.6), self._u(0.5, 0.7))
        return self._new("crate", color=c, color2=self._shade(c, 0.75), texture="slats",
                         pattern_scale=self._u(0.08, 0.14))

    def concrete(self) -> HeldoutMaterial:
        g = self._u(0.45, 0.65)
        return self._new("concrete", color=(g, g, g * 0.97), color2=(g * 0.8,) * 3, texture="mottled",
                         pattern_scale=1.0)

    def greenery(self) -> HeldoutMaterial:
        c = _hsv(self._u(0.22, 0.36), self._u(0.5, 0.8), self._u(0.25, 0.45))
        return self._new("greenery", color=c, color2=self._shade(c, 0.5), texture="speckle", pattern_scale=0.02)

    def planter(self) -> HeldoutMaterial:
        c = _hsv(self._u(0, 1), self._u(0.0, 0.3), self._u(0.15, 0.6))
        return self._new("planter", color=c, texture="mottled", pattern_scale=1.0, specular_strength=0.2)

    def canvas(self) -> HeldoutMaterial:
        return self._new("canvas", color=_hsv(self._u(0, 1), self._u(0, 0.2), self._u(0.7, 0.95)),
                         texture="canvas", pattern_scale=1.0)

    def glass(self) -> HeldoutMaterial:
        """Tinted glass (clear, green, blue or bronze), opacity 0.04-0.25."""
        tint = [(0.85, 0.9, 0.9), (0.7, 0.85, 0.75), (0.7, 0.8, 0.92), (0.8, 0.7, 0.55)][int(self.rng.integers(4))]
        return self._new("glass", color=tint, texture="mottled", pattern_scale=1.0, transparent=True, specular=True,
                         specular_strength=0.9, shininess=250.0, opacity=self._u(0.04, 0.25))

    def emitter(self, colour=(1.0, 0.97, 0.9), strength: float = 3.0) -> HeldoutMaterial:
        """A light fitting's glowing surface."""
        return self._new("emitter", color=tuple(float(c) for c in colour), texture="mottled", pattern_scale=1.0,
                         emissive=strength)

    def sky(self) -> HeldoutMaterial:
        return self._new("sky", color=_hsv(self._u(0.55, 0.62), self._u(0.15, 0.45), self._u(0.8, 0.95)),
                         texture="mottled", pattern_scale=1.0, emissive=self._u(0.8, 1.5))

    def exterior(self) -> HeldoutMaterial:
        """The building across the street, seen through windows (lit by daylight: emissive)."""
        c = _hsv(self._u(0, 1), self._u(0.1, 0.35), self._u(0.4, 0.7))
        return self._new("facade", color=c, color2=_hsv(0.58, 0.25, 0.35), texture="facade", pattern_scale=1.0,
                         emissive=self._u(0.35, 0.7))

    def paving(self) -> HeldoutMaterial:
        c = _hsv(self._u(0, 1), self._u(0, 0.1), self._u(0.35, 0.55))
        return self._new("paving", color=c, color2=self._shade(c, 0.7), texture="hexagon", pattern_scale=0.4,
                         emissive=0.4)

    def marking(self) -> HeldoutMaterial:
        """Painted floor markings (aisles, safety lines)."""
        c = [(0.95, 0.78, 0.1), (0.95, 0.95, 0.92), (0.2, 0.55, 0.3)][int(self.rng.integers(3))]
        return self._new("marking", color=c, texture="mottled", pattern_scale=1.0)


def renderer_textures(materials: list) -> tuple[np.ndarray, np.ndarray]:
    """Stacked textures ``(M, 256, 256, 3)`` and tile edges ``(M,)`` of held-out materials.

    Raises
    ------
    TypeError
        If a material is not a :class:`HeldoutMaterial`.
    """
    for m in materials:
        if not isinstance(m, HeldoutMaterial):
            raise TypeError(f"material {m.name!r} is not a held-out material")
    return np.stack([m.albedo_texture() for m in materials]), np.array([m.tile_m for m in materials], dtype=np.float64)
