"""The rclpy glue both nodes share: parameters, QoS, message conversion and the node
runner, and the hot path's CDR codec, wait-set loop and loop statistics."""
