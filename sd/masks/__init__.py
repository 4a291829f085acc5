"""Foundation-model masks: example collection, mask models (SegFormer, PerSAM, corrupted
GT) behind one interface, and their quality report. See sd.masks.base for the interface."""
from sd.masks.base import (MaskModel, MaskSpec, load_mask_source, make_obs_hook,
                           mask_model_label, parse_spec)

__all__ = ["MaskModel", "MaskSpec", "load_mask_source", "make_obs_hook", "mask_model_label",
           "parse_spec"]
