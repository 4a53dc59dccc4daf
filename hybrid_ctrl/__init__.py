"""hybrid-ctrl: scenario schema, diagram assembly, scripted controllers and the command line."""

__version__ = "0.1.0"
