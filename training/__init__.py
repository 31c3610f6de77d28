"""Unsupervised SemARFlow training: losses, augmentation, datasets, trainer, synthetic scenes."""
