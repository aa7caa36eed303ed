"""Data: sequences and annotations, training datasets, pair sampling, crops and augmentation, motion blur,
and the synthetic UAV benchmark generator."""
