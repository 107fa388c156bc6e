"""Missions: items, the vehicle side of the MAVLink mission protocol, and flying a mission as a trajectory."""
