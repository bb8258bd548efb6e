"""Calibration of IIA* (and of the walker) to human runs, in parts: the human walks and their
held-out share (`walks`), where the generated runs go (`pairs`), the runs generated and
measured in memory (`factory`), the searched parameters (`space`) and the objective
(`objective`); `service.calibrate` runs the search (docs/calibration.md)."""
