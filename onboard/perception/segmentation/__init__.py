"""The camera's water segmentation (seed paper Section V-B1): an eWaSR-style network, labels
made without hand work, CutMix training, ONNX export and onnxruntime inference on the boat."""
