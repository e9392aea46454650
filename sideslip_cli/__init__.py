"""sideslip-cli: the click layer and the pipeline that wires formats, filters and reports."""

__version__ = "0.1.0"
