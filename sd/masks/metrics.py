"""Agreement of binary masks with the ground truth: IoU, precision and recall, pooled over
pixels (torch tensors) or per frame (numpy arrays). Used by the mask models' evaluation,
the objective's logged metrics and the drivers' episode IoU; nothing here imports torch."""
from __future__ import annotations


def binary_stats(pred, truth) -> dict[str, float]:
    """IoU, precision, recall of bool tensors (any shape), pooled over all pixels.
    Empty denominators give 1.0 (nothing to find / nothing claimed is a perfect score)."""
    pred, truth = pred.bool(), truth.bool()
    tp = (pred & truth).sum().item()
    fp = (pred & ~truth).sum().item()
    fn = (~pred & truth).sum().item()
    iou = tp / (tp + fp + fn) if (tp + fp + fn) else 1.0
    precision = tp / (tp + fp) if (tp + fp) else 1.0
    recall = tp / (tp + fn) if (tp + fn) else 1.0
    return {"iou": iou, "precision": precision, "recall": recall}


def frame_iou(pred, truth):
    """Per-frame IoU of bool arrays (..., H, W) -> (...); empty union gives 1."""
    inter = (pred & truth).sum(axis=(-2, -1))
    union = (pred | truth).sum(axis=(-2, -1))
    return (inter / union.clip(min=1)) * (union > 0) + (union == 0)
