"""Shipped MaskMVS weights (safetensors; the model config is in the file metadata)."""
