"""Loomo gateway: the PC-side TCP client of the Loomo socket protocol (real robot or services.loomo_sim),
bridging its six ports to the Zenoh topics camera, x_imu, p_obj (robot -> pipeline) and bboxes, control_cmds
(pipeline -> robot)."""
