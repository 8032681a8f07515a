"""A Python SITL that is a PX4 on the wire: the paper's quadrotor (eqs. 1-2), the attitude
ANN-TSMC as its onboard attitude controller, and PX4's MAVLink behaviour.

It imports from ``offboard`` only the pure control laws, the configuration schema, the
trajectories and metrics (data, not wire meaning) and the transport plumbing; it reads the
wire (frames, thrust, setpoints, modes) with its own code.
"""
