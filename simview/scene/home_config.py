"""Parameters of a generated home (:class:`HomeConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

from simview.errors import SimViewError

#: Where a home's furniture comes from.
FURNITURE = ("procedural", "sh3d")

_DEFAULT_MIN_GOALS = (
    ("bed", 1),
    ("chair", 3),
    ("couch", 3),
    ("tv", 3),
    ("toilet", 1),
    ("plant", 3),
)


@dataclass(frozen=True)
class HomeConfig:
    """Parameters of a generated home.

    Attributes:
        min_rooms: fewest rooms (>= 3: living room, bedroom, bathroom are always present).
        max_rooms: most rooms (<= 6).
        min_area: smallest floor area in m² (footprint to the outer walls' centre lines).
        max_area: largest floor area in m².
        wall_height: floor-to-ceiling height in metres.
        door_height: height of door openings in metres (clear height is 5 cm less: the frame).
        door_width: (min, max) width of door openings in metres (clear width is 8 cm less).
        min_goal_counts: (category, minimum instances) the home must contain.
        texture_size: side in pixels of the large textures (fabrics use half).
        max_attempts: layouts tried before giving up (per storey).
        storeys: 1, or 2 for an upper storey of the same footprint on a floor slab over the
            ground floor (no stairs: the robot explores each floor on its own).
        furniture: ``"procedural"`` (parametrised boxes and cylinders) or ``"sh3d"`` (models of
            the Sweet Home 3D libraries, ``simview assets fetch``).
    """

    min_rooms: int = 3
    max_rooms: int = 6
    min_area: float = 60.0
    max_area: float = 130.0
    wall_height: float = 2.6
    door_height: float = 2.1
    door_width: tuple[float, float] = (1.0, 1.2)
    min_goal_counts: tuple[tuple[str, int], ...] = _DEFAULT_MIN_GOALS
    texture_size: int = 256
    max_attempts: int = 60
    storeys: int = 1
    furniture: str = "procedural"

    def __post_init__(self) -> None:
        """Reject impossible configurations."""
        if not 3 <= self.min_rooms <= self.max_rooms <= 6:
            raise SimViewError(
                "rooms must satisfy 3 <= min_rooms <= max_rooms <= 6, "
                f"got {self.min_rooms}..{self.max_rooms}"
            )
        if not 20.0 <= self.min_area <= self.max_area <= 300.0:
            raise SimViewError(
                f"floor area range {self.min_area}..{self.max_area} m² "
                "must lie in 20..300 and be ordered"
            )
        if not 2.2 <= self.door_height + 0.1 <= self.wall_height <= 5.0:
            raise SimViewError(
                "wall_height must be in [door_height + 0.1, 5] m and door_height >= 2.1 m"
            )
        if not 0.9 <= self.door_width[0] <= self.door_width[1] <= 2.0:
            raise SimViewError(f"door_width {self.door_width} must be ordered within 0.9..2.0 m")
        if not 32 <= self.texture_size <= 1024:
            raise SimViewError(f"texture_size must be in 32..1024 px, got {self.texture_size}")
        if self.max_attempts < 1:
            raise SimViewError("max_attempts must be >= 1")
        if self.storeys not in (1, 2):
            raise SimViewError(f"storeys must be 1 or 2, got {self.storeys!r}")
        if self.furniture not in FURNITURE:
            raise SimViewError(f"furniture must be one of {FURNITURE}, got {self.furniture!r}")
