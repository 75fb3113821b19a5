# API tensors and constructor arguments (kind: python; `sample` is the runner's small vocabulary).
cases:
  - id: controller-wrong-input-width
    kind: python
    code: "sample.controller()(torch.zeros(4, 3))"
    error: ValueError
    match: "input must be \\[\\*batch_shape=\\(\\), \\.\\.\\., I=2\\], got \\(4, 3\\)"
  - id: controller-bad-tnorm
    kind: python
    code: "sample.controller(tnorm='max')"
    error: ValueError
    match: "tnorm: 'max' is not one of 'min', 'product'"
