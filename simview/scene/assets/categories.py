"""The curated map from Sweet Home 3D catalog entries to SimView categories.

Each :class:`Role` names what a piece is used as in a home (a dining chair, an armchair, a
nightstand ...), the SimView category its instances get, and the catalog ids (stable across
library versions) that may play it. The lists were picked by hand from the five libraries of
Debian's ``sweethome3d-furniture`` 1.8: pieces a home has, of a plausible size, without
characters, vehicles, outdoor pieces, children's furniture or models bundling several objects.
Models the Debian package ships without a texture they name (several Scopia ones) are not
listed. ``tests/scene/test_assets_library.py`` checks every id against the real library.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Role:
    """What a piece plays in a home.

    Attributes:
        name: the role (``dining_chair``).
        category: the SimView category of its instances (``chair``).
        ids: catalog ids (``CatalogEntry.id``) that may play it.
    """

    name: str
    category: str
    ids: tuple[str, ...]


def _ids(prefix: str, *names: str) -> tuple[str, ...]:
    return tuple(f"{prefix}#{n}" for n in names)


_CC0 = "Blend Swap CC-0"
_CCBY = "Blend Swap CC-BY"
_KL = "Kator Legaz"
_SC = "Scopia"

_ROLES = (
    Role(
        "dining_chair",
        "chair",
        _ids(_CC0, "oakChair", "sillaBlanca", "chair", "antiqueChair", "chairWithCushion")
        + _ids(_CC0, "chair2", "osakaChair", "thonet")
        + _ids(_CCBY, "cafe_set_tonon_chair", "chairWithCushion", "ella_chair_f", "plaidChair")
        + _ids(_CCBY, "kitchenChair", "chair3", "chair4")
        + _ids(_KL, "dining-chair")
        + _ids(_SC, "chair3", "chair4", "chair", "white_kitchen_chair"),
    ),
    Role(
        "armchair",
        "chair",
        _ids(_CC0, "armchair2", "modernArmchair", "winchesterArmchair")
        + _ids(_CCBY, "armchair1", "fotel", "armChair2")
        + _ids(_KL, "mid-century-chair")
        + _ids(_SC, "armchair3", "armchair", "armchair1", "armchair2", "modern_armchair"),
    ),
    Role(
        "office_chair",
        "chair",
        _ids(_CC0, "armchair") + _ids(_KL, "office-chair") + _ids(_SC, "office_chair"),
    ),
    Role(
        "sofa",
        "couch",
        _ids(_CC0, "couch", "sofa2", "winchesterSofa")
        + _ids(_CCBY, "sofa2", "sofa3", "couch3")
        + _ids(_KL, "futon-couch", "mid-century-sofa")
        + _ids(_SC, "clear_sofa", "simple_sofa", "burlap_sofa", "leather_sofa")
        + _ids(_SC, "sofa_white_beige"),
    ),
    Role(
        "double_bed",
        "bed",
        _ids(_CC0, "bed1", "bed2", "bedWithTexture", "bed3")
        + _ids(_CCBY, "lettoCloud")
        + _ids(_SC, "bed1"),
    ),
    Role("single_bed", "bed", _ids(_CCBY, "juniorBed") + _ids(_SC, "captains-bed")),
    Role("tv", "tv", _ids(_CC0, "led_tv") + _ids(_SC, "tv")),
    Role("wall_tv", "tv", _ids(_SC, "wall-flat-tv")),
    Role(
        "toilet",
        "toilet",
        _ids(_CC0, "toiletsUnit") + _ids(_CCBY, "toilets_unit_jay_hardy", "modernToilet"),
    ),
    Role(
        "floor_plant",
        "plant",
        _ids(_CC0, "decorativePlant", "plant", "orchids")
        + _ids(_CCBY, "mediumIndoorPlant", "spatifilum", "yuccaPlant", "decorativePlant")
        + _ids(_SC, "maceta", "ficus"),
    ),
    Role(
        "small_plant",
        "plant",
        _ids(_CC0, "littlePlant", "cactus", "augalas")
        + _ids(_CCBY, "succulentPlant", "tulip", "tulips", "white_lily")
        + _ids(_SC, "bonsai-tree"),
    ),
    Role(
        "dining_table",
        "table",
        _ids(_CC0, "oakTable", "tableWithTablecloth")
        + _ids(_CCBY, "table")
        + _ids(_KL, "glass-dining-table")
        + _ids(_SC, "black_table", "table4", "metal_glass_table", "round-table")
        + _ids(_SC, "white_kitchen_table", "table-with-leaning-feet"),
    ),
    Role(
        "coffee_table",
        "table",
        _ids(_CCBY, "coffeeTable")
        + _ids(_SC, "saloon_table", "coffee_table", "table_wood_and_iron", "coffee-table2"),
    ),
    Role("side_table", "table", _ids(_CCBY, "cafe_set_mota_table", "cafe_set_tonon_table")),
    Role(
        "desk",
        "table",
        _ids(_CC0, "lbDesk")
        + _ids(_CCBY, "biurko3", "simpleDesk")
        + _ids(_SC, "kids_wooden_desk", "wooden_table_office"),
    ),
    Role("nightstand", "cabinet", _ids(_CC0, "bedsideTable2") + _ids(_CCBY, "bedsideTable")),
    Role(
        "wardrobe",
        "cabinet",
        _ids(_CC0, "wardrobeWithSlidingDoors", "cupboard")
        + _ids(_CCBY, "wardrobe", "wardrobe2")
        + _ids(_SC, "wardrobe1"),
    ),
    Role("dresser", "cabinet", _ids(_CCBY, "dresserWithDrawers", "chest")),
    Role("tv_stand", "cabinet", _ids(_CCBY, "tvStand", "dresserWithDrawers")),
    Role(
        "kitchen_cabinet",
        "cabinet",
        _ids(_CC0, "lowerCabinet", "drawersCabinet")
        + _ids(_CCBY, "kitchenLowerCabinet", "kitchenSmallLowerCabinet", "kitchenDrawersCabinet"),
    ),
    Role(
        "kitchen_upper",
        "cabinet",
        _ids(_CC0, "upperCabinet", "glassDoorCabinet")
        + _ids(_CCBY, "kitchenUpperCabinet", "kitchenSmallUpperCabinet", "kitchenGlassDoorCabinet"),
    ),
    Role("stove", "stove", _ids(_CCBY, "largeStove")),
    Role("kitchen_sink", "sink", _ids(_CC0, "sinkCabinet") + _ids(_CCBY, "kitchenSink")),
    Role(
        "washbasin",
        "sink",
        _ids(_CC0, "washbasin", "modernVanity") + _ids(_CCBY, "washbasin_jay_hardy"),
    ),
    Role(
        "refrigerator",
        "refrigerator",
        _ids(_CC0, "refrigerator", "largeFridge") + _ids(_KL, "fridge"),
    ),
    Role("bathtub", "bathtub", _ids(_CCBY, "bath_jay_hardy") + _ids(_SC, "islandBath")),
    Role(
        "bookcase",
        "shelf",
        _ids(_CC0, "bookcase", "shelves", "verticalShelves")
        + _ids(_CCBY, "bookcase")
        + _ids(_KL, "utility-shelving", "full-bookcase"),
    ),
    Role("floor_lamp", "lamp", _ids(_KL, "pedestal-vase-lamp") + _ids(_SC, "living_lamp")),
    Role(
        "table_lamp",
        "lamp",
        _ids(_CC0, "desklamp")
        + _ids(_CCBY, "lamp")
        + _ids(_SC, "desk_lamp2", "little_lamp1", "little_lamp2", "table_lamp"),
    ),
    Role("rug", "rug", _ids(_KL, "oriental-rug") + _ids(_SC, "round-carpet")),
    Role("bath_mat", "rug", _ids(_KL, "bathmat")),
    Role(
        "small_object",
        "decoration",
        _ids(_SC, "vase1", "vase2", "vase3", "jar", "bowl", "bowlWithFruits", "apples", "teapot")
        + _ids(_CCBY, "book", "laptop", "clock")
        + _ids(_KL, "bowl"),
    ),
)

#: Role name -> :class:`Role`.
ROLES: dict[str, Role] = {r.name: r for r in _ROLES}
#: The roles each goal category is played by.
GOAL_ROLES: dict[str, tuple[str, ...]] = {
    "chair": ("dining_chair", "armchair", "office_chair"),
    "couch": ("sofa",),
    "bed": ("double_bed", "single_bed"),
    "tv": ("tv", "wall_tv"),
    "toilet": ("toilet",),
    "plant": ("floor_plant", "small_plant"),
}


def category_of(catalog_id: str) -> str | None:
    """The SimView category a catalog id is mapped to, or None when it is not used."""
    for r in _ROLES:
        if catalog_id in r.ids:
            return r.category
    return None
