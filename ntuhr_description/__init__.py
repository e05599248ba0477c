"""The NTUHR-II (and NTUHR-I) robot model, kinematics, walking and the PyBullet simulation."""
