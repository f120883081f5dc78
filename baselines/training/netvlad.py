"""Deprecated name of :mod:`baselines.training.description_branch` (renamed in issue 23, apart from the NetVLAD
layer :mod:`baselines.unified.netvlad`); importing it warns and gives the new module itself."""

from placebench.deprecation import alias_module

alias_module(__name__, "baselines.training.description_branch")
