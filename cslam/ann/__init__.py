"""The ANN sensor model's life cycle: data sets, the MLP, training, files, evaluation.

Modules: `features` (pure numpy inputs a robot computes itself), `dataset`
(the on-disk columnar format and splits), `gendata` (simulated data),
`model` (torch MLP), `train` (Levenberg-Marquardt and Adam), `io` (model
files), `evaluate` (per-band error figures). torch is imported only by
`model`, `train` and `io`, so importing this package stays light.
"""
