"""Calibration of IIA* (and of the walker) to human runs, in parts: the human walks and their
held-out share (`walks`), where the generated runs go (`pairs`), the runs generated and
measured in memory (`factory`, by a `RunSpec`), the searched parameters (`space`), the
objective and its evaluation (`objective`) and the search of one stage (`search`);
`service.calibrate` runs the calibration (docs/calibration.md)."""
