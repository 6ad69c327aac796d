"""The simulated MAVLink autopilot with traffic and faults: a program of its own.

Run it as ``python -m sitl_tests.sim`` or ``ccrrt sim``; only those entry points and ``ccrrt demo``
import it from the companion side.
"""
