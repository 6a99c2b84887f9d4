"""File formats: BVH read/write, MJCF export (formats apart from the math)."""
from .bvh import BVHFile, BVHImport, ImportReport, load_bvh, parse_bvh, read_bvh_file, write_bvh
from .mjcf import character_to_mjcf, from_mujoco, to_mujoco

__all__ = ["BVHFile", "BVHImport", "ImportReport", "character_to_mjcf", "from_mujoco", "load_bvh",
           "parse_bvh", "read_bvh_file", "to_mujoco", "write_bvh"]
