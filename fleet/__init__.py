"""The fleet runtime's wire layer: Zenoh key space, msgpack messages, JSON schemas and the MCAP logger."""
