"""The machinery the studies share: their typed configs, policy loading and evaluation,
statistics, effect sizes, the walking check and the file writers. Imports no study and no
part of the pipeline."""
