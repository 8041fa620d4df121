"""The FMU sources: one module per block of Fig. 2, the NetworkChannel, the hardware bridges (DeviceBridge,
RosDevice, RosSwarm), and the baselines that take the place of the controllers (P+d, wave variables, TDPA).

Each module name is unique (``hsi_<block>``) because all Python FMUs loaded in
one process share ``sys.modules``. ``model_base`` is the machinery every FMU
shares, whatever the FMI version; ``slave_base`` puts it on pythonfmu (FMI 2.0)
and ``slave_base3`` on pythonfmu3 (FMI 3.0).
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
    "RosSwarm": "hsi_ros_swarm",
    "RosDevice": "hsi_ros_device",
    "PdMasterController": "hsi_pd_master_controller",
    "PdSwarmController": "hsi_pd_swarm_controller",
    "WaveEncoder": "hsi_wave_encoder",
    "TdpaPort": "hsi_tdpa_port",
}
