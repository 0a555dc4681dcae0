"""The rclpy glue both nodes share: parameter declaration and the node runner, QoS
profiles, message conversion, the lockstep answer tag and the background-spun node; the
hot path's CDR codec (``codec``), its wait-set loop and lean reader (``wait_loop``) and
the loop's cycle-time, GC and priority helpers (``loop_stats``).
"""
