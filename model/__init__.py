"""Pure computation: units, the static roll model, CG-height estimators, parameter estimation,
uncertainty and the verdict. Imports nothing else of the project."""
