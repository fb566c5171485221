"""Geometry of the input meshes: validation and topology, the connectivity that a frame carries
as pytree leaves, triangle soups, the working scale, Laplacians (cotan, corner, intrinsic) and
the intrinsic geometry of edge lengths.

The first stage of the pipeline (`geometry -> blend -> realize -> frame`); it depends only on
`jaxinterp.solve`.
"""

from ._combinatorics import validate_faces as validate_faces
from ._connectivity import Connectivity as Connectivity, connectivity as connectivity
from ._intrinsic import (
    corner_angles as corner_angles,
    triangle_inequality as triangle_inequality,
)
from ._laplacian import (
    EdgeLaplacian as EdgeLaplacian,
    corner_laplacian as corner_laplacian,
    cotangents as cotangents,
    edge_laplacian as edge_laplacian,
)
from ._mesh import (
    Mesh as Mesh,
    check_pair as check_pair,
    check_same_faces as check_same_faces,
    signed_areas as signed_areas,
    validate_mesh as validate_mesh,
)
from ._soup import soup_triangles as soup_triangles
from ._topology import MeshTopology as MeshTopology, mesh_topology as mesh_topology
