"""ANN-TSMC offboard controller for PX4 over MAVLink.

Layout: ``offboard.control`` holds the pure control laws; around them live the configuration,
frames, thrust model, trajectories, the MAVLink link core and the daemon. The daemon never
imports ``plant_sitl``; the commands that simulate import it lazily.
"""

__version__ = "0.1.0"
