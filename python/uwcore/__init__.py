"""uwcore: Python bindings of uw, underwater active stereo.

The heavy lifting happens in Rust (`uwcore._uwcore`); this package is a thin, typed facade.
Errors raised by uw derive from :class:`UwError`; I/O errors are :class:`OSError`.
"""

from uwcore._uwcore import (
    FormatError,
    InvalidParameterError,
    MismatchError,
    NumericalError,
    PinholeCamera,
    Rig,
    StereoCalibration,
    UwError,
    __version__,
)

__all__ = [
    "FormatError",
    "InvalidParameterError",
    "MismatchError",
    "NumericalError",
    "PinholeCamera",
    "Rig",
    "StereoCalibration",
    "UwError",
    "__version__",
]

# --- geometry3d: triangulation, point clouds, meshes, export ---
from uwcore._uwcore import (  # noqa: E402
    estimate_normals,
    mesh_from_disparity,
    poisson_reconstruct,
    project_refractive,
    radius_outlier_indices,
    read_ply,
    statistical_outlier_indices,
    triangulate_disparity,
    triangulate_refractive,
    write_glb,
    write_obj,
    write_ply,
)

__all__ += [
    "estimate_normals",
    "mesh_from_disparity",
    "poisson_reconstruct",
    "project_refractive",
    "radius_outlier_indices",
    "read_ply",
    "statistical_outlier_indices",
    "triangulate_disparity",
    "triangulate_refractive",
    "write_glb",
    "write_obj",
    "write_ply",
]
# --- end geometry3d ---
