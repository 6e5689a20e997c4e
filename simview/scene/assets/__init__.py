"""Real furniture: the Sweet Home 3D libraries (Debian ``sweethome3d-furniture``).

:mod:`.fetch` (getting the ``.sh3f`` files), :mod:`.catalog` (their catalogs as
:class:`~.catalog.CatalogEntry` records), :mod:`.categories` (the curated map to SimView
categories), :mod:`.obj` and :mod:`.models` (OBJ + MTL + textures -> cached meshes placed as
Sweet Home 3D places them), :mod:`.library` (a home's view of it all), :mod:`.pieces` and
:mod:`.programmes` (furnishing rooms with them), :mod:`.attribution` (``ATTRIBUTION.txt``).
``docs/assets.md`` describes the whole. The package itself imports nothing, so that the scene
writer can use :mod:`.attribution` without loading the rest.
"""
