"""Footstep planning for NTUHR-II: NF1 navigation function, RRT with discrete controls, footstep generator."""
