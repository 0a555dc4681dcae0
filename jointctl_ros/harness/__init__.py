"""The measurement harness: the recorder of the nodes' topics and the two-host network lab."""
