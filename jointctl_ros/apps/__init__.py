"""Process tools: the bringup entry script, child-process management and the core demo."""
