"""Basis point set encoding of point clouds."""

from fpte.bps.bps import BasisPointSet, BpsConfig, sample_ball

__all__ = ["BasisPointSet", "BpsConfig", "sample_ball"]
