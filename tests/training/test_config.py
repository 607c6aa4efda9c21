"""The Hydra config tree: every variant x data source composes and validates; bad
input fails with a clear message before anything is trained."""

import inspect

import pytest
from hydra.errors import ConfigCompositionException, MissingConfigException
from omegaconf import OmegaConf

from gmnn.training.config import CONFIG_DIR, compose
from gmnn.training.losses import build_loss
from gmnn.training.registries import LOSSES
from gmnn.training.train import build_loggers, num_classes_of, validate_config

VARIANTS = ["gmnn", "pointmixer", "gtnn"]


@pytest.fixture
def esd_root(tmp_path):
    root = tmp_path / "ESD"
    (root / "ESD-1").mkdir(parents=True)
    return root


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("source", ["synthetic", "esd"])
def test_every_variant_and_source_composes(variant, source, esd_root, tmp_path):
    over = [f"model={variant}", f"data={source}", f"output_dir={tmp_path / 'out'}"]
    if source == "esd":
        over.append(f"data.root={esd_root}")
    cfg = compose("train", over)
    assert cfg.model._target_.startswith("gmnn.models")
    assert cfg.data._target_ == "gmnn.data.datamodule.EventDataModule"
    model = OmegaConf.to_container(cfg.model, resolve=True)
    assert model.get("num_classes", 16) == 16 == num_classes_of(cfg)
    assert model.get("in_channels", cfg.data.in_channels) == cfg.data.in_channels
    if source == "synthetic":
        validate_config(cfg)  # the esd case needs real sequences in root: covered below


def test_defaults_and_hydra_settings(tmp_path):
    cfg = compose("train", [f"output_dir={tmp_path}"], return_hydra_config=True)
    choices = cfg.hydra.runtime.choices
    assert (choices.data, choices.model, choices.trainer, choices.logger) == ("synthetic_agnostic", "gmnn", "default", "csv")
    # the default data is the synthetic default with the object-vs-background task
    syn = compose("train", ["data=synthetic", f"output_dir={tmp_path}"]).data
    assert cfg.data.class_agnostic is True and cfg.data.num_classes == 2 and cfg.model.num_classes == 2
    assert syn.class_agnostic is False and syn.num_classes == 16
    # the same data settings, at a smaller size under its own root (switching tasks does not regenerate)
    own = ("class_agnostic", "num_classes", "root", "synthetic")
    assert {k: v for k, v in cfg.data.items() if k not in own} == {k: v for k, v in syn.items() if k not in own}
    assert cfg.data.root != syn.root
    assert cfg.data.synthetic.n_train < syn.synthetic.n_train
    assert {k: v for k, v in cfg.data.synthetic.items() if k not in ("n_train", "n_test", "duration_s")} == \
        {k: v for k, v in syn.synthetic.items() if k not in ("n_train", "n_test", "duration_s")}
    assert cfg.hydra.job.chdir is False
    assert cfg.hydra.run.dir.startswith("outputs/") and cfg.hydra.sweep.dir.startswith("multirun/")
    assert cfg.plugins == [] and cfg.ckpt_path is None and cfg.evaluate is True and cfg.seed == 42
    assert cfg.optimizer.name == "adamw" and cfg.logger.csv.save_dir == str(tmp_path)


def assert_papers_recipe(cfg):
    """Only what the paper's "Training" section states (and our stated choices: L = 4, the
    loss, the epoch count); anything beyond it is off."""
    opt = {k: v for k, v in OmegaConf.to_container(cfg.optimizer).items() if v is not None}  # null: not passed
    assert opt == {"name": "sgd", "lr": 0.001, "momentum": 0.9, "weight_decay": 1e-4}
    assert cfg.scheduler is None
    # label_smoothing null: the registered loss's own default, which is no smoothing
    loss = OmegaConf.to_container(cfg.model.loss)  # the segmentor's loss node (issue 31)
    assert loss == {"name": "cross_entropy", "class_weights": None, "label_smoothing": None}
    assert inspect.signature(LOSSES.get("cross_entropy")).parameters["label_smoothing"].default == 0.0
    assert build_loss(loss, 16).options == {}
    d = cfg.data
    assert (d.batch_size, d.window_ms, d.stride_ms, d.n_max, d.subsample) == (4, 100, None, 10000, "recent")
    assert d.use_polarity is False  # the paper drops polarity from the node features
    assert d.effective_subsets == 4  # the effective scheme is on
    assert d.augment.enabled is False  # the paper names no augmentation
    assert d.min_events <= 1  # graphs of any size are kept
    assert cfg.trainer.gradient_clip_val is None


def test_paper_experiment_overrides_primary_config(tmp_path):
    cfg = compose("train", ["experiment=paper", f"output_dir={tmp_path}"])
    assert_papers_recipe(cfg)
    validate_config(cfg)
    # what goes beyond the paper stays a named option on top of the recipe
    more = compose("train", ["experiment=paper", "data.augment.enabled=true", "data.min_events=100",
                             "trainer.gradient_clip_val=1.0", f"output_dir={tmp_path}"])
    assert more.data.augment.enabled is True and more.data.min_events == 100 and more.trainer.gradient_clip_val == 1.0


def test_esd_data_defaults_are_the_papers(esd_root):
    cfg = compose("train", ["data=esd", f"data.root={esd_root}", "output_dir=x"])
    assert_papers_recipe(cfg)
    # the data base's defaults are the paper's data settings (no recipe needed to get them),
    # and esd.yaml extends that base without restating them
    from gmnn.config.data import DataConfig

    base = DataConfig()
    assert base.effective_subsets == 4 and base.augment.enabled is False and base.min_events <= 1 and base.n_max == 10000
    esd_file = OmegaConf.load(CONFIG_DIR / "data" / "esd.yaml")
    assert "/gmnn_data@_here_" in esd_file.defaults and not {"n_max", "effective_subsets", "augment"} & set(esd_file)
    # data=esd brings the paper's optimisation (conf/recipe/esd.yaml), the same as experiment=paper
    paper = compose("train", ["experiment=paper", "output_dir=x"])
    for key in ("optimizer", "model.loss"):
        assert OmegaConf.to_container(OmegaConf.select(cfg, key)) == OmegaConf.to_container(OmegaConf.select(paper, key)), key
    assert cfg.optimizer.name == "sgd" and cfg.scheduler is None
    both = compose("train", ["data=esd", f"data.root={esd_root}", "experiment=paper", "output_dir=x"])
    assert OmegaConf.to_container(both.optimizer) == OmegaConf.to_container(cfg.optimizer)
    # the command line still wins, and data without a recipe keeps train.yaml's default
    mine = compose("train", ["data=esd", f"data.root={esd_root}", "optimizer.name=adamw", "optimizer.lr=0.01", "output_dir=x"])
    assert (mine.optimizer.name, mine.optimizer.lr) == ("adamw", 0.01)
    assert compose("train", ["data=synthetic", "output_dir=x"]).optimizer.name == "adamw"
    # so does a data config given inline instead of a data group choice
    inline = compose("train", ["~data", "+data={_target_:x,num_classes:3,in_channels:0}", "output_dir=x"])
    assert inline.optimizer.name == "adamw" and inline.data.num_classes == 3


def test_unknown_key_is_refused():
    with pytest.raises(ConfigCompositionException, match="Could not override 'no_such_key'"):
        compose("train", ["no_such_key=1"])
    with pytest.raises(ConfigCompositionException, match="trainer.no_such_arg"):
        compose("train", ["trainer.no_such_arg=3"])


@pytest.mark.parametrize("group", ["model", "data", "trainer", "logger", "experiment"])
def test_unknown_group_option_lists_the_known_ones(group):
    with pytest.raises(MissingConfigException) as err:
        compose("train", [f"{group}=no_such_option"])
    msg = str(err.value)
    assert "no_such_option" in msg and "Available options" in msg


def test_bad_data_roots(tmp_path):
    with pytest.raises(ValueError, match=r"data\.root.*pass data\.root="):
        validate_config(compose("train", ["data=esd", "output_dir=x"]))
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="is empty"):  # as the data module says it
        validate_config(compose("train", ["data=esd", f"data.root={empty}", "output_dir=x"]))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        validate_config(compose("train", ["data=esd", f"data.root={tmp_path / 'nope'}", "output_dir=x"]))


@pytest.mark.parametrize(
    "override, error, match",
    [
        ("optimizer.name=lion", ValueError, "unknown optimizer 'lion'"),
        ("scheduler.name=poly", ValueError, "unknown scheduler 'poly'"),
        ("model.loss.name=dice", ValueError, r"^model\.loss\.name: unknown loss 'dice'"),
        ("+loss.name=focal", ValueError, r"^loss: the losses are nodes of the model now: write model\.loss"),
        ("model._target_=gmnn.models.NoSuchNet", ValueError, r"^model\._target_: 'gmnn\.models\.NoSuchNet' is not a registered model"),
        ("+plugins=[no_such_plugin_module]", ImportError, "no_such_plugin_module"),
    ],
)
def test_bad_settings_fail_validation(override, error, match, tmp_path):
    over = [override, f"output_dir={tmp_path}"]
    if override.startswith("+plugins"):
        over = ["plugins=[no_such_plugin_module]", f"output_dir={tmp_path}"]
    with pytest.raises(error, match=match):
        validate_config(compose("train", over))


def test_bad_checkpoint_path(tmp_path):
    corrupt = tmp_path / "bad.ckpt"
    corrupt.write_bytes(b"\x00" * 64)
    with pytest.raises(ValueError, match="not a readable PyTorch checkpoint"):
        validate_config(compose("train", [f"ckpt_path={corrupt}", f"output_dir={tmp_path}"]))
    with pytest.raises(FileNotFoundError):
        validate_config(compose("train", [f"ckpt_path={tmp_path / 'none.ckpt'}", f"output_dir={tmp_path}"]))


def test_loggers_compose_and_missing_packages_are_named(tmp_path):
    cfg = compose("train", ["logger=[csv,tensorboard,mlflow]", f"output_dir={tmp_path}"])
    assert set(cfg.logger) == {"csv", "tensorboard", "mlflow"}
    import importlib.util

    if importlib.util.find_spec("tensorboard") is None and importlib.util.find_spec("tensorboardX") is None:
        with pytest.raises(ValueError, match="pip install tensorboard"):
            build_loggers(compose("train", ["logger=tensorboard", f"output_dir={tmp_path}"]), tmp_path)
    csv_only = build_loggers(compose("train", [f"output_dir={tmp_path}"]), tmp_path)
    assert [type(l).__name__ for l in csv_only] == ["CSVLogger"]


def test_eval_config_composes(tmp_path, esd_root):
    cfg = compose("eval", ["ckpt=[a.ckpt,b.ckpt]", "data=esd", f"data.root={esd_root}"])
    assert list(cfg.ckpt) == ["a.ckpt", "b.ckpt"] and cfg.data.source == "esd"
    assert cfg.report.timing.batch_size == 40 and cfg.report.boundary_px == 2.0
    plain = compose("eval", ["ckpt=x.ckpt"])
    assert plain.data is None and plain.out_dir is None  # each checkpoint's stored data config


def test_config_dir_is_the_repository_conf():
    assert (CONFIG_DIR / "train.yaml").is_file() and (CONFIG_DIR / "eval.yaml").is_file()
