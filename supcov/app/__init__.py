"""The top layer: in-process engine, launcher and command line; may import every process package."""
