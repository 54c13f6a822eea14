"""The seeded material factory: paints, floors, furniture surfaces, glass, mirrors, outdoors."""

from __future__ import annotations

import numpy as np

from pdcmap.data.scenes.types import Material


class Palette:
    """Seeded material factory; every material it makes gets a unique name."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self._count = 0

    def _new(self, kind: str, **kw) -> Material:
        self._count += 1
        seed = int(self.rng.integers(0, 2**31 - 1))
        return Material(name=f"{kind}_{self._count}", texture_seed=seed, **kw)

    def _jitter(self, color, amount=0.06) -> tuple[float, float, float]:
        c = np.clip(np.asarray(color) + self.rng.uniform(-amount, amount, 3), 0.0, 1.0)
        return tuple(float(x) for x in c)

    def _pick(self, options):
        return options[int(self.rng.integers(len(options)))]

    # walls, floors, ceilings
    def paint(self) -> Material:
        base = self._pick([(0.92, 0.91, 0.87), (0.88, 0.85, 0.78), (0.82, 0.84, 0.85), (0.80, 0.86, 0.82),
                           (0.86, 0.80, 0.72), (0.78, 0.82, 0.88), (0.93, 0.93, 0.93), (0.75, 0.62, 0.52)])
        if self.rng.random() < 0.15:
            return self._new("wallpaper", color=self._jitter(base, 0.03), color2=self._jitter(base, 0.08),
                             pattern="stripes", pattern_scale=float(self.rng.uniform(0.05, 0.15)))
        return self._new("paint", color=self._jitter(base, 0.03), pattern="plain")

    def ceiling(self) -> Material:
        return self._new("ceiling", color=self._jitter((0.95, 0.95, 0.94), 0.02), pattern="plain")

    def wood_floor(self) -> Material:
        base = self._pick([(0.62, 0.45, 0.30), (0.75, 0.60, 0.42), (0.45, 0.30, 0.20), (0.80, 0.72, 0.58)])
        glossy = self.rng.random() < 0.35
        # Varnished wood shows highlights but still returns depth: not flagged specular.
        return self._new("wood_floor", color=self._jitter(base), color2=self._jitter(np.asarray(base) * 0.8),
                         pattern="wood", pattern_scale=float(self.rng.uniform(0.12, 0.22)),
                         specular_strength=0.35 if glossy else 0.05, shininess=60.0)

    def tiles(self, glossy: bool | None = None) -> Material:
        glossy = bool(self.rng.random() < 0.5) if glossy is None else glossy
        base = self._pick([(0.85, 0.85, 0.82), (0.70, 0.70, 0.72), (0.80, 0.74, 0.64), (0.55, 0.58, 0.60)])
        checker = self.rng.random() < 0.3
        c2 = self._jitter((0.2, 0.2, 0.22)) if checker else self._jitter(base, 0.05)
        # Only polished tiles are mirror-like enough to lose the IR pattern.
        polished = glossy and bool(self.rng.random() < 0.4)
        return self._new("tiles", color=self._jitter(base, 0.04), color2=c2, pattern="checker" if checker else "tiles",
                         pattern_scale=float(self.rng.uniform(0.25, 0.6)), specular=polished,
                         specular_strength=0.5 if glossy else 0.05, shininess=80.0)

    def carpet(self) -> Material:
        base = self._pick([(0.45, 0.45, 0.48), (0.30, 0.35, 0.45), (0.55, 0.50, 0.42), (0.35, 0.40, 0.35)])
        return self._new("carpet", color=self._jitter(base), pattern="noise", pattern_scale=0.02)

    def concrete(self) -> Material:
        return self._new("concrete", color=self._jitter((0.58, 0.58, 0.56), 0.05), pattern="noise",
                         pattern_scale=0.03)

    def marble(self, glossy: bool = True) -> Material:
        base = self._pick([(0.90, 0.89, 0.86), (0.25, 0.25, 0.27), (0.85, 0.80, 0.72)])
        return self._new("marble", color=self._jitter(base, 0.03), color2=self._jitter(np.asarray(base) * 0.7),
                         pattern="marble", pattern_scale=0.3, specular=glossy, specular_strength=0.6,
                         shininess=100.0, dark=bool(np.mean(base) < 0.3))

    # furniture
    def wood(self) -> Material:
        base = self._pick([(0.70, 0.55, 0.38), (0.50, 0.34, 0.22), (0.85, 0.75, 0.60), (0.35, 0.22, 0.14)])
        return self._new("wood", color=self._jitter(base), color2=self._jitter(np.asarray(base) * 0.82),
                         pattern="wood", pattern_scale=float(self.rng.uniform(0.15, 0.4)), specular_strength=0.08)

    def laminate(self) -> Material:
        base = self._pick([(0.92, 0.92, 0.90), (0.75, 0.75, 0.74), (0.60, 0.62, 0.65), (0.88, 0.85, 0.78)])
        return self._new("laminate", color=self._jitter(base, 0.03), pattern="plain", specular_strength=0.1)

    def fabric(self) -> Material:
        base = self._pick([(0.35, 0.38, 0.45), (0.55, 0.25, 0.22), (0.30, 0.45, 0.35), (0.70, 0.65, 0.55),
                           (0.50, 0.50, 0.52), (0.25, 0.30, 0.50), (0.75, 0.55, 0.30)])
        return self._new("fabric", color=self._jitter(base), pattern="noise", pattern_scale=0.01)

    def bedding(self) -> Material:
        base = self._pick([(0.92, 0.92, 0.90), (0.70, 0.78, 0.88), (0.85, 0.75, 0.70), (0.60, 0.70, 0.60)])
        if self.rng.random() < 0.4:
            return self._new("bedding", color=self._jitter(base, 0.03), color2=self._jitter(np.asarray(base) * 0.75),
                             pattern="stripes", pattern_scale=float(self.rng.uniform(0.04, 0.12)))
        return self._new("bedding", color=self._jitter(base, 0.03), pattern="noise", pattern_scale=0.01)

    def leather(self) -> Material:
        if self.rng.random() < 0.6:
            return self._new("black_leather", color=self._jitter((0.05, 0.05, 0.05), 0.02), pattern="noise",
                             pattern_scale=0.01, dark=True, specular=True, specular_strength=0.4, shininess=30.0)
        return self._new("leather", color=self._jitter((0.45, 0.28, 0.16)), pattern="noise", pattern_scale=0.01,
                         specular=True, specular_strength=0.35, shininess=30.0)

    def metal(self) -> Material:
        return self._new("steel", color=self._jitter((0.72, 0.73, 0.75), 0.04), pattern="plain", specular=True,
                         specular_strength=0.9, shininess=120.0)

    def painted_metal(self) -> Material:
        """Powder-coated metal (shelving, frames): glossy to look at, but returns depth."""
        base = self._pick([(0.85, 0.45, 0.1), (0.2, 0.35, 0.6), (0.55, 0.57, 0.6), (0.9, 0.9, 0.88)])
        return self._new("painted_metal", color=self._jitter(base, 0.04), pattern="plain", specular_strength=0.3,
                         shininess=40.0)

    def black_metal(self) -> Material:
        return self._new("black_metal", color=self._jitter((0.06, 0.06, 0.07), 0.02), pattern="plain", dark=True,
                         specular=True, specular_strength=0.5, shininess=60.0)

    def screen(self) -> Material:
        return self._new("screen", color=(0.02, 0.02, 0.025), pattern="plain", dark=True, specular=True,
                         specular_strength=0.9, shininess=200.0)

    def glass(self) -> Material:
        return self._new("glass", color=self._jitter((0.80, 0.90, 0.88), 0.03), pattern="plain", transparent=True,
                         specular=True, specular_strength=0.8, shininess=200.0,
                         opacity=float(self.rng.uniform(0.08, 0.2)))

    def mirror(self) -> Material:
        return self._new("mirror", color=(0.85, 0.86, 0.87), pattern="plain", specular=True, specular_strength=1.0,
                         shininess=300.0, reflectivity=float(self.rng.uniform(0.75, 0.9)))

    def plastic(self) -> Material:
        base = self._pick([(0.85, 0.20, 0.15), (0.15, 0.45, 0.75), (0.95, 0.80, 0.20), (0.90, 0.90, 0.88),
                           (0.20, 0.60, 0.30)])
        return self._new("plastic", color=self._jitter(base), pattern="plain", specular_strength=0.3, shininess=50.0)

    def cardboard(self) -> Material:
        return self._new("cardboard", color=self._jitter((0.66, 0.50, 0.33), 0.04), pattern="noise",
                         pattern_scale=0.05)

    def books(self) -> Material:
        return self._new("books", color=(0.5, 0.3, 0.2), pattern="books", pattern_scale=0.035)

    def foliage(self) -> Material:
        return self._new("foliage", color=self._jitter((0.20, 0.42, 0.16), 0.05),
                         color2=self._jitter((0.10, 0.25, 0.08), 0.03), pattern="foliage", pattern_scale=0.05)

    def terracotta(self) -> Material:
        return self._new("pot", color=self._jitter((0.70, 0.38, 0.24), 0.05), pattern="noise", pattern_scale=0.05)

    def artwork(self) -> Material:
        c1 = tuple(float(x) for x in self.rng.uniform(0.1, 0.95, 3))
        c2 = tuple(float(x) for x in self.rng.uniform(0.1, 0.95, 3))
        return self._new("artwork", color=c1, color2=c2, pattern=self._pick(["marble", "stripes", "checker"]),
                         pattern_scale=float(self.rng.uniform(0.05, 0.2)))

    def whiteboard(self) -> Material:
        return self._new("whiteboard", color=(0.95, 0.95, 0.96), pattern="plain", specular=True,
                         specular_strength=0.6, shininess=80.0)

    def light_fixture(self) -> Material:
        return self._new("light_fixture", color=(1.0, 0.98, 0.92), pattern="plain", emissive=2.5)

    # outdoors
    def sky(self) -> Material:
        return self._new("sky", color=self._jitter((0.62, 0.78, 0.95), 0.04), pattern="plain", emissive=1.6)

    def outdoor(self) -> Material:
        if self.rng.random() < 0.5:
            return self._new("trees", color=self._jitter((0.22, 0.40, 0.18), 0.05),
                             color2=self._jitter((0.12, 0.22, 0.10), 0.03), pattern="foliage", pattern_scale=0.4,
                             emissive=0.6)
        return self._new("facade", color=self._jitter((0.70, 0.55, 0.45), 0.06),
                         color2=self._jitter((0.55, 0.50, 0.48), 0.04), pattern="brick", pattern_scale=0.25,
                         emissive=0.6)

    def ground(self) -> Material:
        return self._new("ground", color=self._jitter((0.35, 0.45, 0.25), 0.05), pattern="noise",
                         pattern_scale=0.3, emissive=0.5)
