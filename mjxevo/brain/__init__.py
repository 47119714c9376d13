"""Robot brains: the array genotype, the CPG network and its discrete map."""

from mjxevo.brain.cpg import CpgMap, CpgNetwork, cpg_map, cpg_network
from mjxevo.brain.genotype import BrainLayout, brain_layout, extract_params, write_back

__all__ = ["BrainLayout", "CpgMap", "CpgNetwork", "brain_layout", "cpg_map", "cpg_network", "extract_params", "write_back"]
