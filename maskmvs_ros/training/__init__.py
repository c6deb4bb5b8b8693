"""Two-stage MaskMVS training (paper Sec. 4): MaskNet with BCE, then DispNet with multi-scale L1."""
