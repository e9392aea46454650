"""One module per sub-command; each defines one click command named ``command``."""
