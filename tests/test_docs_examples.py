"""The code examples of the docs run as written."""

import re
import shutil
from pathlib import Path

import torch

import gmnn.ops
from gmnn.ops import KNN

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _python_blocks(page: str):
    return re.findall(r"```python\n(.*?)```", (DOCS / page).read_text(), flags=re.S)


def test_operators_md_knn_plugin_example_registers_a_working_backend():
    blocks = [b for b in _python_blocks("operators.md") if "@KNN.register" in b]
    assert len(blocks) == 1
    name = re.search(r'@KNN.register\("(\w+)"\)', blocks[0]).group(1)
    try:
        exec(compile(blocks[0], "docs/operators.md", "exec"), {})
        assert name in KNN.names()
        pos = torch.rand(200, 3)
        batch = torch.repeat_interleave(torch.arange(2), 100)
        got = gmnn.ops.knn(pos, pos, 8, batch, batch, backend=name)
        ref = gmnn.ops.knn(pos, pos, 8, batch, batch, backend="scipy")
        d = lambda idx: (pos[idx] - pos[:, None]).norm(dim=-1)  # noqa: E731
        assert torch.allclose(d(got), d(ref), atol=1e-6)
        assert bool((batch[got] == batch[:, None]).all())
    finally:
        KNN.unregister(name)


def _block_with(page: str, marker: str, lang: str) -> str:
    blocks = [b for b in re.findall(rf"```{lang}\n(.*?)```", (DOCS / page).read_text(), flags=re.S) if marker in b]
    assert len(blocks) == 1, f"{page}: expected one ```{lang} block with {marker!r}, found {len(blocks)}"
    return blocks[0]


def test_operators_md_mixer_plugin_is_selected_from_yaml_and_trains(tmp_path, monkeypatch):
    """The mixer of docs/operators.md, written to a module named in `plugins:`, and the model
    config of that page, composed from the packaged configs, build a model whose blocks are
    that mixer, and the gradient reaches them."""
    import sys

    from torch_geometric.data import Batch, Data

    from gmnn.models import GMNN, build_model, check_model_config
    from gmnn.models.registries import MIXERS
    from gmnn.registry import import_user_modules
    from gmnn.training.config import CONFIG_DIR, compose

    code = _block_with("operators.md", "@MIXERS.register", "python")
    name = re.search(r'@MIXERS.register\("(\w+)"\)', code).group(1)
    yaml_text = _block_with("operators.md", f"name: {name}", "yaml")
    (tmp_path / "my_mixers.py").write_text(code)
    conf = tmp_path / "conf"
    shutil.copytree(CONFIG_DIR, conf)
    (conf / "model" / "my_gmnn.yaml").write_text(yaml_text)
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        cfg = compose("train", ["model=my_gmnn", "plugins=[my_mixers]", "data=synthetic",
                                "++model.backbone.widths=[8,16,16,32,32]", "++model.head.hidden=8"], config_dir=conf)
        import_user_modules(list(cfg.plugins))  # what every entry point does before building
        assert name in MIXERS and cfg.model.backbone.mixer.name == name and cfg.model.backbone.mixer.k == 8
        check_model_config(cfg.model)  # what train.py checks before a run folder is made
        model = build_model(cfg.model)
        mixers = [m for m in model.modules() if type(m).__name__ == "NearestMean"]
        table = GMNN.DEFAULTS["backbone"]
        assert len(mixers) == sum(table["enc_blocks"]) + sum(table["dec_blocks"]) and mixers[0].k_max == 8
        g = torch.Generator().manual_seed(0)
        batch = Batch.from_data_list([Data(pos=torch.rand(300, 3, generator=g)) for _ in range(2)])
        out = model(batch)
        assert out.shape == (600, 16)
        out.square().mean().backward()
        assert all(m.lin.weight.grad is not None and m.lin.weight.grad.abs().sum() > 0 for m in mixers)
    finally:
        MIXERS.unregister(name)
        sys.modules.pop("my_mixers", None)
