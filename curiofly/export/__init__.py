"""Trained policies out of their run folders: model folders (and, later, ONNX / TorchScript / C)."""
