"""Multi-view face tracking and recognition: skin/background models, Multi-CAMSHIFT, PCA + SVM."""
