"""Graspable objects: the ObjectSpec type, procedural builders, the library and mesh import.

Quaternions are wxyz and lengths metres throughout; see :mod:`fpte.scene.objects.object_spec`.
"""

from fpte.scene.objects import procedural as procedural
from fpte.scene.objects.library import SPLITS as SPLITS
from fpte.scene.objects.library import get_object as get_object
from fpte.scene.objects.library import list_objects as list_objects
from fpte.scene.objects.library import object_library as object_library
from fpte.scene.objects.library import object_split as object_split
from fpte.scene.objects.mesh_import import MESH_EXTENSIONS as MESH_EXTENSIONS
from fpte.scene.objects.mesh_import import MeshDirectory as MeshDirectory
from fpte.scene.objects.mesh_import import MeshReport as MeshReport
from fpte.scene.objects.mesh_import import cache_dir as cache_dir
from fpte.scene.objects.mesh_import import load_mesh_directory as load_mesh_directory
from fpte.scene.objects.mesh_import import load_mesh_object as load_mesh_object
from fpte.scene.objects.mesh_import import open_mesh_directory as open_mesh_directory
from fpte.scene.objects.mesh_import import survey_mesh_directory as survey_mesh_directory
from fpte.scene.objects.mesh_solid import Solid as Solid
from fpte.scene.objects.mesh_solid import make_solid as make_solid
from fpte.scene.objects.object_spec import PART_KINDS as PART_KINDS
from fpte.scene.objects.object_spec import ObjectPart as ObjectPart
from fpte.scene.objects.object_spec import ObjectSpec as ObjectSpec
