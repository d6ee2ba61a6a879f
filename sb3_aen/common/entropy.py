"""The learned entropy coefficient alpha of the SAC family (AEN-SAC, AEN-TQC, AEN-CrossQ), written once.

SB3's SAC and sb3-contrib's TQC and CrossQ each write the same temperature step inline in their ``train``; the AEN
variants rewrite ``train`` (the AEN enters the critics and the TD target), so they share this piece instead of
copying it three times. The step is SAC's (Haarnoja et al. 2018, eq. 18):
``loss(log alpha) = -mean(log alpha (log pi(a|s) + target_entropy))`` with ``log pi`` detached.
"""

from __future__ import annotations

import torch as th


def ent_coef_loss(log_ent_coef: th.Tensor, log_prob: th.Tensor, target_entropy: float) -> th.Tensor:
    """SAC's temperature loss ``-mean(log alpha (log pi + target_entropy))``, ``log pi`` a constant."""
    return -(log_ent_coef * (log_prob + target_entropy).detach()).mean()


class EntropyCoefficientMixin:
    """alpha as the SAC-family algorithm holds it: ``log_ent_coef`` and its optimizer when learned
    (``ent_coef="auto"``), else the fixed ``ent_coef_tensor``."""

    # as SAC, TQC and CrossQ declare them (multiple inheritance needs the same types)
    ent_coef_optimizer: th.optim.Adam | None
    log_ent_coef: th.Tensor | None
    ent_coef_tensor: th.Tensor
    target_entropy: str | float

    @property
    def _learns_ent_coef(self) -> bool:
        return self.ent_coef_optimizer is not None and self.log_ent_coef is not None

    def _current_ent_coef(self) -> th.Tensor:
        """alpha now (detached): exp(log alpha) when learned, else the fixed value."""
        return th.exp(self.log_ent_coef.detach()) if self._learns_ent_coef else self.ent_coef_tensor  # type: ignore[union-attr]

    def _step_ent_coef(self, log_prob: th.Tensor) -> th.Tensor | None:
        """One step of the temperature loss on this batch's ``log_prob``; returns the loss (None if alpha is fixed)."""
        if not self._learns_ent_coef:
            return None
        # float(): TQC and CrossQ keep an "auto" target entropy as a numpy float32
        loss = ent_coef_loss(self.log_ent_coef, log_prob, float(self.target_entropy))  # type: ignore[arg-type]
        self.ent_coef_optimizer.zero_grad()  # type: ignore[union-attr]
        loss.backward()
        self.ent_coef_optimizer.step()  # type: ignore[union-attr]
        return loss
