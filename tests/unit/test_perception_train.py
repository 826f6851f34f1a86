"""A smoke run of `pillars train perception` (pillars/study/perception/train.py): two steps on eight frames."""
import json
import math

from pillars.study.perception import train
from services.perception import cnn


def test_two_steps_write_weights_and_provenance(tmp_path):
    out = tmp_path / "w.pt"
    prov = train.train(out, n_train=8, n_val=4, epochs=1, batch=4, max_steps=2, jobs=1, threads=1, log=lambda *a: None)
    assert prov["steps"] == 2 and math.isfinite(prov["final_loss"])
    assert out.is_file()
    saved = json.loads(out.with_suffix(".json").read_text())
    assert saved["train_seeds"] == [0, 7] and saved["data_generator"] and saved["train_data_sha256"]
    net, meta = cnn.load_weights(out)
    assert meta["format"] == cnn.FORMAT


def test_targets_put_a_peak_at_each_centre():
    from pillars.study.perception import dataset as ds
    frames = ds.labelled_frames(3, 4)
    heat, weight, reg, mask = train.targets(frames)
    wanted = sum(1 for f in frames for lb in f.labels if lb.label in ("marker", "person") and not ds.is_dont_care(lb))
    assert 0 < int(mask.sum()) <= wanted
    assert heat.max() == 1.0 and (weight >= 0).all()


def test_commands_parse_without_loading_torch():
    import subprocess
    import sys
    code = ("import sys, argparse; from pillars.study.perception import commands as c; "
            "p = argparse.ArgumentParser(); s = p.add_subparsers(dest='cmd'); "
            "c.add_train_parser(s.add_parser('train').add_subparsers()); "
            "c.add_eval_parser(s.add_parser('eval').add_subparsers()); "
            "a = p.parse_args(['train', 'perception', '--frames', '8']); assert a.frames == 8; "
            "a = p.parse_args(['eval', 'perception', '--detectors', 'cnn']); assert a.detectors == ['cnn']; "
            "assert 'torch' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_auto_precision_takes_bf16_only_where_the_cpu_has_it():
    assert train.auto_precision("flags\t: fpu sse avx avx2 amx_bf16 amx_tile\n")[0] == "bf16"
    assert train.auto_precision("flags\t: fpu avx512f avx512_bf16\n")[0] == "bf16"
    precision, why = train.auto_precision("flags\t: fpu sse avx avx2 fma\n")       # emulated bf16: 10x slower
    assert precision == "fp32" and "amx_bf16" in why
    assert train.auto_precision("")[0] == "fp32"


def test_fine_tuning_starts_from_the_given_weights_and_names_them(tmp_path):
    parent = tmp_path / "parent.pt"
    train.train(parent, n_train=8, n_val=4, epochs=1, batch=4, max_steps=1, jobs=1, threads=1,
                channels=(4, 8, 8, 8, 8), log=lambda *a: None)
    child = tmp_path / "child.pt"
    prov = train.train(child, n_train=8, n_val=4, epochs=1, batch=4, max_steps=1, jobs=1, threads=1,
                       init=parent, precision="fp32", log=lambda *a: None)
    assert prov["channels"] == [4, 8, 8, 8, 8] and prov["precision"] == "fp32"
    assert prov["init"]["file"] == "parent.pt" and len(prov["init"]["sha256"]) == 64
    assert prov["init"]["provenance"]["steps"] == 1
