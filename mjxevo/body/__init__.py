"""Robot bodies: module catalogue, body tree, CPPN genotype, decoder, descriptors."""

from mjxevo.body.descriptors import Descriptors, descriptors
from mjxevo.body.develop import develop
from mjxevo.body.modules import ModuleType
from mjxevo.body.tree import Body, Module, build_body

__all__ = ["Body", "Descriptors", "Module", "ModuleType", "build_body", "descriptors", "develop"]
