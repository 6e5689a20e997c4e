"""Importers that turn real data into SimView's own formats.

- :mod:`simview.data.iin`: habitat InstanceImageNav episode files → a query directory.
- :mod:`simview.data.scannet`: ScanNet scans → a scene in the HM3D layout.
- :mod:`simview.data.frames`: recorded robot frames + a labelled map → an observation directory.
- :mod:`simview.data.multiview`: MIRO / ObjectPI multi-view object sets → observation dirs.

Nothing is imported here eagerly, so ``import simview.data`` stays fast and torch-free; the formats
and the exact fields read are documented in ``docs/data.md``.
"""
