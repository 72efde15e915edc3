"""Everything that runs the twin in place of a robot: the gymnasium env and the episode, the
vectorised runner, evaluation, domain randomisation, rendering, the SITL (pty and frame
clock, twin bridge, CAN bus, device models, viewer) and the HITL (QEMU boards, the Linux
port)."""
