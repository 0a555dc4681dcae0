"""The live web dashboard (executable ``dashboard``): the arm, its reference and errors in
a browser, and controls that reach the nodes only through their topics, services and
parameters. See docs/dashboard.md.
"""
