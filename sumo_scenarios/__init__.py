"""SUMO junction, roundabout and merge networks (plain XML sources built with netconvert)
and their seeded traffic demand. Needs no torch."""
