"""Importers: CAN (with CAN databases), MCAP and tables into aligned SI / ISO 8855 channels."""
