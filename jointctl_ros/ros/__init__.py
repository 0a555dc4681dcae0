"""The rclpy glue both nodes share: parameter declaration and the node runner, QoS
profiles, message conversion, the lockstep answer tag and the background-spun node.
"""
