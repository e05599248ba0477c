"""Bringup, runtime conventions, shared message conversions, bags and the ntuhr CLI."""
