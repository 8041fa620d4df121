"""python -m hsi_cosim.cli: the hsi-cosim command."""
from hsi_cosim.cli import entry

entry()
