"""Procedural indoor scenes: rooms, furniture from primitives, windows, doors, glass.

A :class:`Scene` is one triangle mesh in a z-up world frame (metres) with a material per
triangle, point lights, and the 2D layout a trajectory planner needs (walkable floor
rectangles and the footprints of everything standing on the floor). Scenes are built by
seeded generators, one per family in :data:`SCENE_FAMILIES`; the same ``(family, seed,
config)`` always gives the same scene.

Materials carry a procedural colour texture (``pattern`` evaluated over a tileable
square of ``tile_m`` metres, see :func:`material_texture`) and the flags the sensor model
needs: ``specular`` (glossy surfaces, mirrors), ``dark`` (IR-absorbing) and
``transparent`` (glass).

Room sizes follow DESIGN.md §1.2: 3-15 m per side, 2.4-3.5 m high (halls up to 4.5 m),
so that in halls, corridors and large living rooms the far walls lie beyond the sensor's
6 m range.

One module per part of the generator:

============== ==========================================================================
``types``      the data types: :class:`Material`, :class:`Light`, :class:`Obstacle`,
               :class:`Room`, :class:`SceneConfig`, :class:`Scene`
``mesh``       :class:`MeshBuilder` (boxes, cylinders, quads into one mesh) and the
               local frame of a furniture piece
``materials``  :class:`Palette`, the seeded material factory
``textures``   the procedural tileable textures (:func:`material_texture`)
``placement``  furniture footprints, overlap tests, rejection sampling inside a room
``furniture``  tables, chairs, shelves, cabinets, beds, sofas, ... from primitives
``builder``    the scene builder: room shells with doors and windows, lights,
               decorations, the outdoor backdrop
``furnishing`` surface materials and furniture layout of each room kind
``families``   the layout of each family and :func:`make_scene`, :func:`box_room_scene`
============== ==========================================================================
"""

from pdcmap.data.scenes.builder import DOOR_HEIGHT
from pdcmap.data.scenes.families import box_room_scene, make_scene
from pdcmap.data.scenes.materials import Palette
from pdcmap.data.scenes.mesh import MeshBuilder
from pdcmap.data.scenes.textures import TEXTURE_SIZE, material_texture, texture_tile_m
from pdcmap.data.scenes.types import (
    SCENE_FAMILIES,
    SIDES,
    Light,
    Material,
    Obstacle,
    Room,
    Scene,
    SceneConfig,
)

__all__ = [
    "SCENE_FAMILIES", "SIDES", "DOOR_HEIGHT", "TEXTURE_SIZE",
    "Material", "Light", "Obstacle", "Room", "SceneConfig", "Scene",
    "MeshBuilder", "Palette",
    "material_texture", "texture_tile_m",
    "make_scene", "box_room_scene",
]
