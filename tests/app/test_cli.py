import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deepao.cli import build_parser, main
from deepao.engine import exr


def subcommands():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return sorted(action.choices)


def test_help_on_every_subcommand(capsys):
    names = subcommands()
    assert {"demo", "gbuffer", "gt"} <= set(names)
    for name in names:
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0
        assert "usage: deepao " + name in capsys.readouterr().out


def test_console_script_help():
    out = subprocess.run([sys.executable, "-m", "deepao", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "gbuffer" in out and "gt" in out


def test_gbuffer_and_gt_commands(tmp_path, scene_and_camera):
    scene, cam = scene_and_camera
    assert main(["gbuffer", str(scene), "--camera", str(cam), "--out", str(tmp_path / "g")]) == 0
    d, n = exr.read_gbuffer(tmp_path / "g")
    assert d.shape == (20, 24) and (d > 0).any()
    assert main(["gt", str(scene), "--camera", str(cam), "--radius", "1", "--rays", "16",
                 "--out", str(tmp_path / "t")]) == 0
    ao = exr.read_ao(tmp_path / "t" / "ao.exr", shape=(20, 24))
    assert (tmp_path / "t" / "ao.png").is_file()
    assert np.all(ao[d == 0] == 1) and ao.min() < 1


def test_infer_and_eval_take_deepao_presets(tmp_path, scene_and_camera, capsys):
    """``deepao infer --preset high`` runs the shipped high model (torch and GLSL agree on it,
    within the model tolerance, and it is not the default's AO); beside --model, --preset is
    one line, exit 2, in infer and eval alike."""
    scene, cam = scene_and_camera
    g = tmp_path / "g"
    assert main(["gbuffer", str(scene), "--camera", str(cam), "--out", str(g)]) == 0
    outs = {}
    for preset, backend in (("medium", "compute"), ("high", "compute"), ("high", "torch")):
        out = tmp_path / f"{preset}_{backend}.exr"
        assert main(["infer", "--preset", preset, "--gbuffer", str(g), "--radius", "0.5",
                     "--camera", str(cam), "--backend", backend, "--out", str(out)]) == 0
        outs[preset, backend] = exr.read_ao(out, shape=(20, 24))
    assert np.abs(outs["high", "compute"] - outs["high", "torch"]).max() <= 1e-4
    assert np.abs(outs["high", "compute"] - outs["medium", "compute"]).max() > 1e-3
    capsys.readouterr()
    for cmd in (["infer", "--gbuffer", str(g), "--radius", "0.5", "--out", "x.exr"],
                ["eval", "--data", str(tmp_path)]):
        assert main(cmd + ["--preset", "high", "--model", "m.pt"]) == 2
        assert "--preset high picks a shipped model; with --model, leave it out" in \
            capsys.readouterr().err


def test_bad_input_exit_code_and_message(tmp_path, scene_and_camera, capsys):
    scene, cam = scene_and_camera
    assert main(["gt", str(scene), "--camera", str(cam), "--radius", "-1",
                 "--out", str(tmp_path / "t")]) == 2
    assert "--radius must be > 0" in capsys.readouterr().err
    assert main(["gbuffer", str(tmp_path / "nope.obj"), "--camera", str(cam),
                 "--out", str(tmp_path / "g")]) == 2
    assert "nope.obj: scene file does not exist" in capsys.readouterr().err


def test_demo_small(tmp_path):
    assert main(["demo", "--out", str(tmp_path / "demo"), "--size", "32", "--rays", "8"]) == 0
    for f in ("depth.exr", "normal.exr", "ao_raytrace.exr", "ao.png", "demo.png", "camera.json",
              "demo.json", "shaded_gtao.png", "ao_gtao.exr", "ao_deepao_high.exr"):
        assert (tmp_path / "demo" / f).is_file(), f
    import json
    res = json.load(open(tmp_path / "demo" / "demo.json"))["results"]
    assert {"raytrace", "deepao", "deepao high", "gtao", "hbao", "ssao", "crytek"} <= set(res)
    assert all(0 <= r["ssim"] <= 1 for k, r in res.items() if k not in ("raytrace", "_columns"))
    # the figure is labelled: one tile per column, scaled up so its name, SSIM and ms read
    from PIL import Image
    sheet = np.asarray(Image.open(tmp_path / "demo" / "demo.png"))
    cols = json.load(open(tmp_path / "demo" / "demo.json"))["results"]["_columns"]
    assert sheet.shape[:2] == (256, 256 * len(cols))
    assert (sheet[2:10, 2:40] < 40).mean() > 0.5          # the dark label box on tile one


def test_label_writes_text_on_a_copy():
    from deepao.engine.images import label
    img = np.ones((60, 120), np.float32)
    out = label(img, ["gtao", "SSIM 0.951"])
    assert out.shape == (60, 120, 3) and out.dtype == np.uint8 and img.min() == 1.0
    box = out[:28, :58]
    assert (box == 0).any() and (box > 200).any()         # dark box, light (antialiased) text
    assert (out[40:, :] == 255).all() and (out[:, 90:] == 255).all()   # the rest untouched


def test_bench_inference_small(tmp_path, capsys):
    """The inference benchmark runs end to end on a tiny image: every variant and torch,
    the default path first (storage-buffer outputs and imageLoad reads on llvmpipe) with
    imageStore and texture reads beside it."""
    import json
    out = tmp_path / "bench.json"
    assert main(["bench", "inference", "--res", "40x24", "--repeats", "1", "--out",
                 str(out)]) == 0
    text = capsys.readouterr().out
    r = json.loads(out.read_text())
    assert r["renderer"] in text and "| store |" in text
    if "llvmpipe" in r["renderer"]:
        assert f"llvmpipe threads: {r['rasteriser_threads']}" in text
    rows = [x for x in r["rows"] if x["width"] == 40]
    assert rows[0]["default"] and rows[0]["backend"] == "compute" and rows[0]["fused"]
    assert {x["store"] for x in rows if x["backend"] == "compute"} >= {"image", rows[0]["store"]}
    # imageLoad reads by default on a CPU rasteriser (texture reads on GPUs), the other beside
    assert "| reads |" in text
    assert rows[0]["reads"] == ("image" if "llvmpipe" in r["renderer"] else "texture")
    assert {x["reads"] for x in rows if x["backend"] == "compute"} == {"texture", "image"}
    torch_row = next(x for x in rows if x["backend"] == "torch-cpu")
    assert r["ratios_fused_compute_over_torch"]["40x24"] == \
        pytest.approx(rows[0]["wall_ms"] / torch_row["wall_ms"])
    # torch also with llvmpipe's thread count, where that differs from torch's own
    import torch
    lp = r["rasteriser_threads"]
    n = int(lp.split()[0]) if lp else None
    same = [x for x in rows if x.get("same_threads")]
    if n and n != torch.get_num_threads():
        assert len(same) == 1 and same[0]["torch_threads"] == n
        assert r["ratios_fused_compute_over_torch_same_threads"]["40x24"] == \
            pytest.approx(rows[0]["wall_ms"] / same[0]["wall_ms"])
        assert "over torch with as many threads as llvmpipe's" in text
    else:
        assert not same and "ratios_fused_compute_over_torch_same_threads" not in r
    assert all(x["wall_ms"] > 0 and x["passes"] for x in rows
               if not x["backend"].startswith("torch-cpu"))
    # kernel variants with their parity beside their speed (fp32 within the model tolerance)
    gl = [x for x in rows if x["backend"] in ("compute", "fragment")]
    assert rows[0]["kernel"] == "lerp"
    assert {x["kernel"] for x in gl} == {"direct", "lerp", "tile", "winograd"}
    assert all(x["max_err_vs_torch"] <= (2e-2 if x["fp16"] else 1e-4) for x in gl), gl
    # what a frame costs: every method's whole frame, the shipped one with its prior's passes
    frames = {x["backend"][7:]: x for x in rows if x.get("frame")}
    assert {"gtao low", "gtao medium", "gtao high", "hbao medium", "ssao medium",
            "crytek medium", "vbao low", "vbao high"} <= set(frames)
    shipped = frames["deepao (shipped: prior + network)"]
    assert shipped["passes"] > frames["gtao low"]["passes"] == 2
    assert "What a frame costs" in text
    # and the shipped high preset's frame, the same passes with a richer prior
    high = frames["deepao high (shipped: prior + network)"]
    assert high["passes"] == shipped["passes"] and high is not shipped
    # two turns: the network's passes twice, a copy and a mean pass, the prior's once
    prior_passes = next(x["passes"] for x in rows if x["backend"].startswith("prior"))
    for name, one in (("deepao", shipped), ("deepao high", high)):
        two = frames[f"{name} 2 turns (shipped: prior + network)"]
        assert two["passes"] == 2 * one["passes"] - prior_passes + 1, name
    # the shipped frames over GTAO medium's and high's, paired per repeat, printed
    assert sorted((q["of"], q["size"], q["over"]) for q in r["frame_ratios"]) == \
        sorted((o, "40x24", y) for o in ("shipped", "shipped high", "shipped 2 turns",
                                         "shipped high 2 turns")
               for y in ("gtao medium", "gtao high"))
    assert "shipped high 2 turns frame / gtao high frame at 40x24" in text
    assert "shipped high frame / gtao high frame at 40x24, paired per repeat" in text
    q = next(q for q in r["frame_ratios"] if q["over"] == "gtao medium" and q["of"] == "shipped")
    assert q["median"] == pytest.approx(shipped["wall_ms_runs"][0] /
                                        frames["gtao medium"]["wall_ms_runs"][0])
    assert "shipped frame / gtao medium frame at 40x24, paired per repeat" in text


@pytest.mark.parametrize("args,named", [
    (["--size", "0"], "--size"), (["--size", "40000"], "--size"), (["--rays", "0"], "--rays"),
    (["--window", "--frames", "0"], "--frames"),
])
def test_demo_names_a_bad_argument_before_it_writes(tmp_path, capsys, args, named):
    """`deepao demo` checks its numbers first: a one-line error naming the argument, exit 2,
    and no output folder (before, --rays 0 failed after the G-buffer and named 'rays', and
    --size 0 named the camera's 'width')."""
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)] + args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"deepao demo: error: {named} must be") and "\n" not in err, err
    assert not out.exists()


def test_render_refuses_a_size_of_zero(tmp_path, capsys):
    """`deepao render --size 0` said nothing and rendered at the file's own size (0 read as
    'not given'); it is now a one-line error naming --size, with no output folder."""
    scene_file = Path(__file__).resolve().parents[2] / "samples" / "scenes" / "ao_only.json"
    for bad in ("0", "-2"):
        assert main(["render", str(scene_file), "--out", str(tmp_path / "o"), "--size", bad]) == 2
        assert "--size" in capsys.readouterr().err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv,module,extra", [
    (["train", "--data", "d", "--out", "o"], "torch", "train"),
    (["eval", "--data", "d", "--out", "o"], "torch", "train"),
])
def test_a_command_without_its_extra_is_one_line(monkeypatch, capsys, tmp_path, argv, module,
                                                  extra):
    """A command whose extra is not installed (torch for training) says which package and
    which extra in one line, exit 2, instead of a traceback; a missing module that belongs to
    no extra (a bug) still raises."""
    import sys
    from deepao.engine.optional import missing_extra
    for name in [n for n in sys.modules if n.startswith("deepao.training.")
                 and n != "deepao.training.recipes"]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, module, None)     # import torch: ModuleNotFoundError
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"'{module}" in err and f"deepao-gl[{extra}]" in err, err
    assert err.startswith(f"deepao {argv[0]}: error: needs the Python package")
    assert missing_extra(ModuleNotFoundError("x", name="no_such_module")) is None


def test_no_gl_context_is_one_line_without_a_traceback(tmp_path):
    """A machine with neither EGL nor OSMesa: `deepao demo` says so in one line, exit 2."""
    code = (
        "import sys\n"
        "from deepao.engine import context\n"
        "def no(require):\n"
        "    raise OSError('library not found')\n"
        "context._CREATORS.update(egl=no, osmesa=no)\n"
        "from deepao.cli import main\n"
        f"sys.exit(main(['demo', '--out', {str(tmp_path / 'demo')!r}, '--size', '16', "
        "'--rays', '4']))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("deepao demo: error: could not create a headless OpenGL")
    assert "egl" in lines[0] and "osmesa" in lines[0]


@pytest.mark.parametrize("method", ["deepao", "gtao", "hbao", "ssao", "crytek"])
def test_ao_on_a_users_gbuffer_folder(tmp_path, scene_and_camera, method):
    """deepao ao --gbuffer: every method on a G-buffer folder, the same AO as from the scene."""
    scene, cam = scene_and_camera
    g = tmp_path / "g"
    assert main(["gbuffer", str(scene), "--camera", str(cam), "--out", str(g)]) == 0
    assert main(["ao", str(scene), "--camera", str(cam), "--radius", "1", "--method", method,
                 "--out", str(tmp_path / "a")]) == 0
    assert main(["ao", "--gbuffer", str(g), "--camera", str(cam), "--radius", "1",
                 "--method", method, "--out", str(tmp_path / "b")]) == 0
    a = exr.read_ao(tmp_path / "a" / "ao.exr")
    b = exr.read_ao(tmp_path / "b" / "ao.exr")
    assert a.shape == (20, 24) and (a < 1).any()
    np.testing.assert_array_equal(a, b)


def test_ao_gbuffer_errors(tmp_path, scene_and_camera, capsys):
    scene, cam = scene_and_camera
    g = tmp_path / "g"
    main(["gbuffer", str(scene), "--camera", str(cam), "--out", str(g)])
    assert main(["ao", "--gbuffer", str(g), "--radius", "1", "--out", str(tmp_path / "o")]) == 2
    assert "camera.json does not exist" in capsys.readouterr().err
    assert main(["ao", "--gbuffer", str(g), "--camera", str(cam), "--radius", "1",
                 "--method", "raytrace", "--out", str(tmp_path / "o")]) == 2
    assert "needs the scene's geometry" in capsys.readouterr().err
    assert main(["ao", "--radius", "1", "--out", str(tmp_path / "o")]) == 2
    assert "either SCENE or --gbuffer" in capsys.readouterr().err
    assert main(["ao", "--gbuffer", str(g), "--camera", str(cam), "--radius", "1",
                 "--method", "gtao", "--turns", "2", "--out", str(tmp_path / "o")]) == 2
    assert "--turns 2: applies to --method deepao only" in capsys.readouterr().err


def test_ao_two_turns(tmp_path, scene_and_camera):
    """deepao ao --turns 2: the network also on the mirror image, another AO than one turn."""
    scene, cam = scene_and_camera
    out = {}
    for t in ("1", "2"):
        assert main(["ao", str(scene), "--camera", str(cam), "--radius", "1", "--turns", t,
                     "--out", str(tmp_path / t)]) == 0
        out[t] = exr.read_ao(tmp_path / t / "ao.exr")
    assert np.isfinite(out["2"]).all() and not np.array_equal(out["1"], out["2"])


@pytest.mark.parametrize("name,ran,files", [
    ("no_ao", ["gbuffer", "composite"], ["shaded.png", "debug_depth.png"]),
    ("ao_only", ["gbuffer", "ao gtao"], ["ao.exr", "ao.png", "debug_ao.png"]),
    ("ao_composite", ["gbuffer", "ao deepao", "composite"],
     ["ao.exr", "shaded.png", "debug_ao.png", "debug_depth.png", "debug_normal.png"]),
])
def test_render_runs_only_the_effects_a_scene_file_names(tmp_path, capsys, name, ran, files):
    from deepao.commands import render_command
    scene_file = Path(__file__).resolve().parents[2] / "samples" / "scenes" / f"{name}.json"
    got = render_command(scene_file, tmp_path / "o", size=32)
    assert [n for n, _ in got] == ran                      # nothing else ran
    assert all(k > 0 for _, k in got)
    printed = capsys.readouterr().out
    assert printed.startswith("passes that ran: gbuffer (1)")
    for f in files:
        assert (tmp_path / "o" / f).is_file(), f
    if "ao gtao" not in ran and "ao deepao" not in ran:
        assert not (tmp_path / "o" / "ao.exr").exists()
    # the README's example prints what this run printed (its pass counts included)
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    said = [line.split("# prints: ", 1)[1] for line in readme.splitlines()
            if f"samples/scenes/{name}.json" in line and "# prints: " in line]
    if said:
        assert printed.split("passes that ran: ", 1)[1].split(" = ")[0] == said[0].strip()
    assert main(["render", str(scene_file), "--out", str(tmp_path / "cli"), "--size", "16"]) == 0


def test_pack_reads_option(tmp_path, capsys):
    """``deepao pack --reads image`` lists each compute pass's read-only images in pack.json
    and loads them in its shaders; the default (texture) lists none; fragment refuses it in
    one line, exit 2, writing nothing."""
    import json
    assert main(["pack", "--out", str(tmp_path / "t")]) == 0
    assert main(["pack", "--out", str(tmp_path / "i"), "--reads", "image"]) == 0
    for name, want in (("t", False), ("i", True)):
        doc = json.loads((tmp_path / name / "pack.json").read_text())
        assert any(p["images"] for p in doc["passes"]) == want
        srcs = [f.read_text() for f in (tmp_path / name).glob("*.comp")]
        assert any("readonly uniform image2D i_" in t for t in srcs) == want
    capsys.readouterr()
    assert main(["pack", "--out", str(tmp_path / "f"), "--target", "fragment",
                 "--reads", "image"]) == 2
    assert "--reads image needs --target compute" in capsys.readouterr().err
    assert not (tmp_path / "f").exists()


def test_pack_preset_option(tmp_path, capsys):
    """``deepao pack --preset high`` packs the shipped high model, whose prior pass marches
    its own VBAO preset; beside --model it is one line, exit 2, writing nothing."""
    import json
    from deepao.engine import format as fmt
    from deepao.engine.inference.model_file import SHIPPED, SHIPPED_DIR
    for preset in SHIPPED:
        assert main(["pack", "--out", str(tmp_path / preset), "--preset", preset]) == 0
        doc = json.loads((tmp_path / preset / "pack.json").read_text())
        want = fmt.load(SHIPPED_DIR / SHIPPED[preset]).meta["config"]["prior"]["preset"]
        assert doc["prior"]["preset"] == want
    assert json.loads((tmp_path / "high" / "pack.json").read_text())["prior"] != \
        json.loads((tmp_path / "medium" / "pack.json").read_text())["prior"]
    capsys.readouterr()
    assert main(["pack", "--out", str(tmp_path / "both"), "--preset", "high", "--model",
                 str(SHIPPED_DIR / SHIPPED["medium"])]) == 2
    assert "--preset high picks a shipped model; with --model, leave it out" in \
        capsys.readouterr().err
    assert not (tmp_path / "both").exists()


def test_pack_kernel_option(tmp_path, capsys):
    """``deepao pack --kernel``: ``winograd`` packs Winograd 3×3 convs, the default (direct)
    does not; a kernel a target cannot run is one line, exit 2."""
    assert main(["pack", "--out", str(tmp_path / "auto")]) == 0
    assert main(["pack", "--out", str(tmp_path / "wino"), "--kernel", "winograd"]) == 0

    def winograd(folder):
        return any("vec4 v0_3_3 =" in f.read_text() for f in folder.glob("*.comp"))
    assert winograd(tmp_path / "wino") and not winograd(tmp_path / "auto")
    capsys.readouterr()
    assert main(["pack", "--out", str(tmp_path / "f"), "--target", "fragment",
                 "--kernel", "winograd"]) == 2
    assert "--kernel winograd needs the compute target" in capsys.readouterr().err
    assert not (tmp_path / "f").exists()
