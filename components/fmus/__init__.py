"""pythonfmu sources of the FMUs: one module per block of Fig. 2.

Each module name is unique (``hsi_<block>``) because all Python FMUs loaded in
one process share ``sys.modules``. ``slave_base`` is the common machinery.
"""

FMU_MODULES = {
    "HumanOperator": "hsi_human_operator",
    "MasterArm": "hsi_master_arm",
    "MasterController": "hsi_master_controller",
    "DelayLine": "hsi_delay_line",
    "NetworkChannel": "hsi_network_channel",
    "SwarmController": "hsi_swarm_controller",
    "SwarmPlant": "hsi_swarm_plant",
    "DeviceBridge": "hsi_device_bridge",
}
