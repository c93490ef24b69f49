"""Section 3 of the paper: hand workspaces (planar two-finger hands and their four-bar
boundaries, spatial hands of two or more fingers, orientation and dexterous workspaces).
Every function of a disk or ball hand takes one hand, a `PlanarHand` or a `SpatialHand`; the
`general_planar_*` functions take one margin function per finger instead."""

from .extract import PlanarWorkspace as PlanarWorkspace
from .extract import planar_workspace as planar_workspace
from .fourbar import GrashofClass as GrashofClass
from .fourbar import analytic_boundary as analytic_boundary
from .fourbar import coupler_curve as coupler_curve
from .fourbar import coupler_sextic as coupler_sextic
from .fourbar import grashof as grashof
from .fourbar import hand_grashof as hand_grashof
from .general import disk_margin as disk_margin
from .general import disk_sampler as disk_sampler
from .general import fk_sampler as fk_sampler
from .general import general_planar_margin as general_planar_margin
from .general import general_planar_sample as general_planar_sample
from .general import general_planar_workspace as general_planar_workspace
from .general import two_link_finger as two_link_finger
from .hand import PlanarHand as PlanarHand
from .hand import SpatialHand as SpatialHand
from .orientation import DexterousWorkspace as DexterousWorkspace
from .orientation import SpatialDexterousWorkspace as SpatialDexterousWorkspace
from .orientation import planar_dexterous_workspace as planar_dexterous_workspace
from .orientation import spatial_dexterous_workspace as spatial_dexterous_workspace
from .orientation import spatial_orientation_range as spatial_orientation_range
from .planar import planar_orientation_range as planar_orientation_range
from .planar import planar_workspace_area_smooth as planar_workspace_area_smooth
from .planar import planar_workspace_margin as planar_workspace_margin
from .planar import planar_workspace_member as planar_workspace_member
from .planar import planar_workspace_sample as planar_workspace_sample
from .results import WorkspaceResults as WorkspaceResults
from .s7 import s7_mechanism as s7_mechanism
from .s7 import s7_surface as s7_surface
from .sampling import SpatialSamples as SpatialSamples
from .sampling import spatial_workspace_sample as spatial_workspace_sample
from .spatial import MarginOptimizer as MarginOptimizer
from .spatial import SpatialWorkspace as SpatialWorkspace
from .spatial import pair_surface_meridian as pair_surface_meridian
from .spatial import spatial_boundary_labels as spatial_boundary_labels
from .spatial import spatial_shell_bounds as spatial_shell_bounds
from .spatial import spatial_workspace as spatial_workspace
from .spatial import spatial_workspace_margin as spatial_workspace_margin
from .spatial import spatial_workspace_member as spatial_workspace_member
from .spatial import spatial_workspace_volume_smooth as spatial_workspace_volume_smooth
