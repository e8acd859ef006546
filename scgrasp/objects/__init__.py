"""Graspable objects: procedural families, a mesh-folder loader and one catalog over both.

- ``generate(category, seed, variant=None)`` / ``VARIANTS``: procedural families (families.py);
- ``load_mesh_file`` / ``load_folder``: mesh files -> ``ObjectModel`` (loader.py);
- ``ObjectCatalog``, ``ProceduralCatalog``, ``FolderCatalog``, ``open_catalog``: the one object
  source every tool uses, with disjoint train/test seed splits (catalog.py);
- ``python -m scgrasp.objects.gallery``: a contact sheet of the objects (gallery.py).

Importing this package does no work beyond importing numpy/trimesh.
"""

from scgrasp.objects.catalog import FolderCatalog, ObjectCatalog, ProceduralCatalog, open_catalog
from scgrasp.objects.families import VARIANTS, generate
from scgrasp.objects.loader import load_folder, load_mesh_file
from scgrasp.objects.model import CATEGORIES, ObjectModel

__all__ = [
    "CATEGORIES",
    "VARIANTS",
    "FolderCatalog",
    "ObjectCatalog",
    "ObjectModel",
    "ProceduralCatalog",
    "generate",
    "load_folder",
    "load_mesh_file",
    "open_catalog",
]
