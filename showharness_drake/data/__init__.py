"""Episode output: one recorder, one episode folder format."""
