"""Real furniture: the Sweet Home 3D libraries (Debian ``sweethome3d-furniture``).

:mod:`.fetch` (getting the ``.sh3f`` files), :mod:`.catalog` (their catalogs as
:class:`CatalogEntry` records), :mod:`.categories` (the curated map to SimView categories),
:mod:`.obj` and :mod:`.models` (OBJ + MTL + textures -> cached meshes placed as Sweet Home 3D
places them), :mod:`.library` (a home's view of it all), :mod:`.pieces` and :mod:`.programmes`
(furnishing rooms with them). ``docs/assets.md`` describes the whole.
"""

from simview.scene.assets.catalog import CatalogEntry, Library, load_catalog, parse_properties
from simview.scene.assets.fetch import assets_root, fetch_library, library_dir, library_present
from simview.scene.assets.library import FurnitureLibrary, attribution_text, open_library

__all__ = [
    "CatalogEntry",
    "FurnitureLibrary",
    "Library",
    "assets_root",
    "attribution_text",
    "fetch_library",
    "library_dir",
    "library_present",
    "load_catalog",
    "open_library",
    "parse_properties",
]
