"""The static scene: a table in a room with a floor and four walls, and their looks.

The table top is the plane z = 0. The default look (flat colours, like RLBench's default scene) is
what the downstream tasks always use; the pretraining env swaps image textures onto the table, the
walls and the floor (see :mod:`lamp_envs.randomization`).
"""

from __future__ import annotations

from lamp_envs.sim import Simulator

TABLE_HALF = (0.62, 0.70, 0.375)  # the top is at z = 0, the legs reach the floor
TABLE_CENTRE = (-0.30, 0.0, -0.375)
FLOOR_Z = -0.75
ROOM_HALF = 1.8  # walls stand this far from the table centre
WALL_HEIGHT = 2.6

DEFAULT_COLOURS = {
    "table": (0.60, 0.45, 0.32, 1.0),
    "walls": (0.80, 0.78, 0.72, 1.0),
    "floor": (0.45, 0.45, 0.47, 1.0),
}
TEXTURED_TINT = (1.0, 1.0, 1.0, 1.0)


class Room:
    """Builds the table, floor and walls once; :meth:`apply_look` recolours or retextures them."""

    def __init__(self, sim: Simulator):
        self.sim = sim
        cx, cy, _ = TABLE_CENTRE
        self.table = sim.create_box(TABLE_HALF, TABLE_CENTRE, DEFAULT_COLOURS["table"])
        self.floor = sim.create_box(
            (ROOM_HALF, ROOM_HALF, 0.01), (cx, cy, FLOOR_Z - 0.01), DEFAULT_COLOURS["floor"]
        )
        wall_z = FLOOR_Z + WALL_HEIGHT / 2
        thin, tall = 0.01, WALL_HEIGHT / 2
        placements = [((thin, ROOM_HALF, tall), (cx + s * ROOM_HALF, cy, wall_z)) for s in (-1, 1)]
        placements += [((ROOM_HALF, thin, tall), (cx, cy + s * ROOM_HALF, wall_z)) for s in (-1, 1)]
        self.walls = [
            sim.create_box(half, centre, DEFAULT_COLOURS["walls"], collide=False)
            for half, centre in placements
        ]

    def bodies(self) -> list[int]:
        return [body for bodies in self.surfaces().values() for body in bodies]

    def surfaces(self) -> dict[str, list[int]]:
        return {"table": [self.table], "walls": self.walls, "floor": [self.floor]}

    def apply_look(self, textures: dict[str, str | None]) -> None:
        """Set each surface's texture (a PNG path) or, for ``None``, its default colour."""
        for surface, bodies in self.surfaces().items():
            path = textures.get(surface)
            colour = TEXTURED_TINT if path else DEFAULT_COLOURS[surface]
            for body in bodies:
                self.sim.set_look(body, colour, path)
