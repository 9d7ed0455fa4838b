"""The convolutional encoder-decoder wind surrogate: model, training and inference."""
