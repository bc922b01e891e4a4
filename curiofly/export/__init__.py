"""Trained policies out of their run folders: model folders (`model_folder`) and one-file deployable
policies (`deployable`, written as ONNX by `onnx_format`, TorchScript by `torchscript_format`, C99 by
`c_format`, each checked on `observations` from real episodes); the verb is `cli`."""
