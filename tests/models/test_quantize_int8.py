import warnings

import pytest
import torch
from torch import nn

from freespace.core.errors import FreespaceInputError
from freespace.models import CGMNet, load_checkpoint, quantize_dynamic_int8, save_checkpoint


def test_linear_layers_become_int8_and_the_original_stays(make_cgmnet, make_cgms):
    model = make_cgmnet().train()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # torch's deprecation notices are kept inside
        q = quantize_dynamic_int8(model)
    assert q is not model and isinstance(q, CGMNet) and not q.training
    assert type(model.fc1) is nn.Linear and model.training  # untouched
    assert type(q.fc1) is not nn.Linear and "quantized.dynamic" in type(q.fc1).__module__
    assert q.fc1.weight().dtype == torch.qint8
    assert type(q.conv1) is nn.Conv2d and torch.equal(q.mean, model.mean) and q.config == model.config
    x = make_cgms(16)
    with torch.no_grad():
        ref, got = model.eval()(x), q(x)
    assert got.shape == ref.shape and got.dtype == torch.float32
    # int8 weights with a per-tensor scale: logits within a few percent of their spread
    assert float((got - ref).abs().max()) < 0.05 * float(ref.abs().max()) + 1e-3


def test_quantize_after_loading(tmp_path, make_cgmnet, make_cgms):
    save_checkpoint(tmp_path, make_cgmnet())
    model, _ = load_checkpoint(tmp_path)
    q = quantize_dynamic_int8(model)
    with torch.no_grad():
        assert q(make_cgms(2)).shape == (2, 2)


def test_errors():
    with pytest.raises(FreespaceInputError, match=r"nn\.Module"):
        quantize_dynamic_int8("cgmnet")  # type: ignore[arg-type]
