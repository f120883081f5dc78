"""Training the unified network (docs/algorithms.md sections 2-4): the paper's whole recipe, resumable.

Modules, one job each:

- :mod:`~baselines.training.data`: scene data (class-folder tree, Places365 list, traverse scene labels) and
  triplet tuples (positions at 10 m / 25 m, or any EpisodeData's ground truth), checked before training;
- :mod:`~baselines.training.loaders`: transforms and torch Datasets over traverses;
- :mod:`~baselines.training.scene`: the scene branch (cross-entropy, SGD 0.01, x0.1 every 30 epochs);
- :mod:`~baselines.training.clusters`: NetVLAD cluster initialisation (faiss k-means on local features);
- :mod:`~baselines.training.mining` / :mod:`~baselines.training.triplets`: hard-negative mining over a
  descriptor cache, and the triplet ranking loss;
- :mod:`~baselines.training.description_branch`: the description-branch training loop (early stopping on Recall@5);
- :mod:`~baselines.training.pca`: the PCA-whitening fit;
- :mod:`~baselines.training.state` / :mod:`~baselines.training.metrics_log`: resumable state, CSV + curve;
- :mod:`~baselines.training.model`: the glue to :class:`baselines.unified.UnifiedNet` (parts, checkpoints);
- :mod:`~baselines.training.cli`: ``placebench train scene|clusters|netvlad|pca``.
"""
