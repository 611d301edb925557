"""
microflu_common: what every microflu package shares.

Everything here is rclpy-free (importable and testable without ROS) except
:mod:`microflu_common.ros_edge`, the one node-layer module that every node
imports (QoS, message conversion, diagnostics, parameter declaration, the
Jazzy ``main()``).
"""
