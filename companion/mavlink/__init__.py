"""MAVLink: the link, the vehicle clock, the ownship, and the mission protocol client."""
