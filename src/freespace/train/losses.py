"""Segmentation losses beyond cross-entropy: the Lovász-softmax surrogate of the Jaccard index (IoU).

Berman, Triki and Blaschko, "The Lovász-Softmax loss: a tractable surrogate for the optimization of the
intersection-over-union measure in neural networks" (CVPR 2018). For each class c, the pixels' errors
``e_i = |[y_i = c] - p_i(c)|`` sorted in decreasing order are weighted by the increments of the Jaccard loss
``1 - |intersection| / |union|`` as pixels join the prediction one by one (its Lovász extension); the loss is the
mean over classes. For hard (one-hot) probabilities it is exactly ``1 - IoU`` per class, so it optimises the
metric mIoU scores, where cross-entropy optimises per-pixel accuracy (which favours large classes).
"""

from __future__ import annotations

import torch

from freespace.core.errors import FreespaceInputError


def _lovasz_grad(fg_sorted: torch.Tensor) -> torch.Tensor:
    """(P,) float 0/1 ground truth in the order of decreasing error -> (P,) Jaccard-loss increments."""
    gts = fg_sorted.sum()
    intersection = gts - fg_sorted.cumsum(0)
    union = gts + (1.0 - fg_sorted).cumsum(0)
    jaccard = 1.0 - intersection / union
    if fg_sorted.numel() > 1:
        jaccard[1:] = jaccard[1:] - jaccard[:-1].clone()
    return jaccard


def lovasz_softmax(logits: torch.Tensor, labels: torch.Tensor, ignore_index: int | None = 255) -> torch.Tensor:
    """The Lovász-softmax loss of a batch, over the classes present in its labels (a scalar, 0 = perfect).

    Args:
        logits: (B, C, H, W) float class scores.
        labels: (B, H, W) integer class ids 0..C-1, or ``ignore_index`` (not counted).
        ignore_index: the label of pixels left out (None: every pixel counts).

    Returns:
        A 0-d float32 tensor: the mean over the classes present in ``labels`` of each class's Lovász hinge of its
        errors (0 when no pixel is labelled).

    Raises:
        FreespaceInputError: shapes that do not match, or labels outside 0..C-1 (other than ``ignore_index``).
    """
    if logits.ndim != 4 or labels.shape != (logits.shape[0], *logits.shape[2:]):
        raise FreespaceInputError(
            f"lovasz_softmax needs logits (B, C, H, W) and labels (B, H, W), got {tuple(logits.shape)} and "
            f"{tuple(labels.shape)}"
        )
    c = logits.shape[1]
    probs = torch.softmax(logits.float(), dim=1).permute(0, 2, 3, 1).reshape(-1, c)  # (P, C)
    flat = labels.reshape(-1)
    if ignore_index is not None:
        keep = flat != ignore_index
        probs, flat = probs[keep], flat[keep]
    if flat.numel() and (int(flat.min()) < 0 or int(flat.max()) >= c):
        raise FreespaceInputError(f"labels must be class ids 0..{c - 1} or the ignore index {ignore_index}")
    losses = []
    for k in range(c):
        fg = (flat == k).float()
        if not bool(fg.any()):
            continue
        errors = (fg - probs[:, k]).abs()
        errors_sorted, order = torch.sort(errors, descending=True)
        losses.append(torch.dot(errors_sorted, _lovasz_grad(fg[order])))
    if not losses:
        return logits.sum() * 0.0
    return torch.stack(losses).mean()


def partial_label_cross_entropy(
    logits: torch.Tensor, labels: torch.Tensor, allowed: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Cross-entropy of set-valued labels: ``-log sum_{c in S(y)} softmax(logits)_c`` per pixel, summed.

    A label value names the set of classes a pixel may be (``allowed[y]``): a class id its own class alone (the
    plain cross-entropy), a partial label of a source that knows less (CamVid's "road surface": background, ego
    lane or other lanes; "not road": background or obstacle) the classes it does not rule out, so the loss pushes
    probability out of the excluded classes only and leaves the split inside the set alone. A value whose row is
    all False (the ignore index) is not supervised and not counted.

    Args:
        logits: (B, C, H, W) float.
        labels: (B, H, W) int64 label values 0..V-1.
        allowed: (V, C) bool, the classes each label value allows (``LabelScheme.allowed_matrix()``).

    Returns:
        (summed loss over supervised pixels (scalar), number of supervised pixels (scalar, float)).
    """
    if logits.ndim != 4 or labels.shape != (logits.shape[0], *logits.shape[2:]):
        raise FreespaceInputError(
            f"partial_label_cross_entropy needs logits (B, C, H, W) and labels (B, H, W), got "
            f"{tuple(logits.shape)} and {tuple(labels.shape)}"
        )
    if allowed.ndim != 2 or allowed.shape[1] != logits.shape[1] or allowed.dtype != torch.bool:
        raise FreespaceInputError(f"allowed must be (V, {logits.shape[1]}) bool, got {tuple(allowed.shape)}")
    sets = allowed.to(logits.device)[labels.clamp(0, allowed.shape[0] - 1)]  # (B, H, W, C)
    supervised = sets.any(dim=-1)  # (B, H, W)
    sets = sets | ~supervised[..., None]  # unsupervised pixels: every class (finite, then masked out; no NaN grads)
    log_p = torch.log_softmax(logits.float(), dim=1).permute(0, 2, 3, 1)  # (B, H, W, C)
    kept = log_p.masked_fill(~sets, float("-inf")).logsumexp(dim=-1)  # (B, H, W): log P(class in the set)
    loss = -(kept.masked_fill(~supervised, 0.0)).sum()
    return loss, supervised.sum().to(torch.float32)
