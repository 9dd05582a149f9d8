"""Configuration analysis: contact networks, Z and rattlers, rigidity, nonaffine fields, pictures."""
from .coordination import Coordination, rattler_mask
from .fractal import box_counting_dimension, cluster_size_distribution, mass_radius_dimension, unwrap_cluster
from .lattices import dilute_bonds, lattice_packing, square_lattice, triangular_lattice
from .network import ContactNetwork, configuration, contact_forces, periodic_separation, wall_stress
from .nonaffine import (NonaffineField, affine_displacement, d2min, neighbour_pairs, nonaffine_displacement,
                        paper_segments, plot_nonaffine)
from .plotting import plot_bonds, plot_event, plot_packing, plot_segments
from .rigidity import P_C_TRIANGULAR, RigidClusters, pebble_game, rigid_body_bonds, rigidity_threshold_samples
from .stepstrain import StepStrain, StepStrainResult, fit_exponential_tail, relaxation_time, shear_modulus

__all__ = [
    "Coordination", "rattler_mask",
    "box_counting_dimension", "cluster_size_distribution", "mass_radius_dimension", "unwrap_cluster",
    "dilute_bonds", "lattice_packing", "square_lattice", "triangular_lattice",
    "ContactNetwork", "configuration", "contact_forces", "periodic_separation", "wall_stress",
    "NonaffineField", "affine_displacement", "d2min", "neighbour_pairs", "nonaffine_displacement", "paper_segments",
    "plot_nonaffine", "plot_bonds", "plot_event", "plot_packing", "plot_segments",
    "P_C_TRIANGULAR", "RigidClusters", "pebble_game", "rigid_body_bonds", "rigidity_threshold_samples",
    "StepStrain", "StepStrainResult", "fit_exponential_tail", "relaxation_time", "shear_modulus",
]
