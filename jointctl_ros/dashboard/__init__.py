"""The live web dashboard (executable ``dashboard``): the arm, its reference and errors in
a browser, driven only through the nodes' topics, services and parameters."""
