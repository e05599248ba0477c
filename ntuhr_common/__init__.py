"""Plain types, geometry, map I/O, camera intrinsics and the config error every package shares.

This package imports nothing of the project (numpy, PyYAML, Pillow and the standard library
only), so every core may import it and none has to import the runtime package to get a pose.
"""
