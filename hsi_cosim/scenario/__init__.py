"""Scenarios: the system description a run is made from, and its exchange formats.

``loader`` (JSON scenarios: schema, semantic checks, resolution to FMU files
and signals), ``jsonfile`` (reading a JSON file strictly), ``overrides`` (the one way options and sweep cases change a
scenario), ``ssp_read`` (SSP 1.0 archives as scenarios), ``ssp_write`` (SSP and
OSP export). Imports the engine, never the paper or studies layers.
"""
from hsi_cosim.scenario.loader import Scenario, check_initialization, from_dict, load

__all__ = ["Scenario", "check_initialization", "from_dict", "load"]
