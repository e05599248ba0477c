"""Stereo depth for NTUHR-II: rectification, multilevel colour-weighted matching, triangulation, mapping."""
