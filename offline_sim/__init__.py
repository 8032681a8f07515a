"""The offline simulators: the in-process closed loop (sim), the batched and compiled
simulator (batch, kernel), Monte Carlo and tuning. They run the laws of offboard.control
on the plant model of plant_sitl.dynamics, without the wire."""
