import pytest

from deepao.engine import shader_source as ss


def write(d, name, text):
    (d / name).write_text(text)


def test_defines_include_and_line(tmp_path):
    write(tmp_path, "a.glsl", "#version 330\n// hi\n#include \"b.glsl\"\nvoid main() {}\n")
    write(tmp_path, "b.glsl", "float f() { return X; }\n")
    src = ss.load_source("a.glsl", "FRAGMENT_SHADER", {"X": 1.5}, search_dir=tmp_path)
    lines = src.text.splitlines()
    assert lines[0] == "#version 330"
    assert "#define FRAGMENT_SHADER" in lines and "#define X 1.5" in lines
    assert "float f() { return X; }" in src.text
    assert src.files == ("a.glsl", "b.glsl")
    assert src.explain("0(4) : error") == "a.glsl:4 : error"
    assert src.explain("1:1(3): error").startswith("b.glsl:1(3)")


def test_circular_include_fails(tmp_path):
    write(tmp_path, "a.glsl", "#version 330\n#include \"b.glsl\"\n")
    write(tmp_path, "b.glsl", "#include \"a.glsl\"\n")
    with pytest.raises(ss.ShaderError, match="circular #include of 'a.glsl'"):
        ss.load_source("a.glsl", search_dir=tmp_path)


def test_missing_version_and_file(tmp_path):
    write(tmp_path, "a.glsl", "void main() {}\n")
    with pytest.raises(ss.ShaderError, match="must begin with #version"):
        ss.load_source("a.glsl", search_dir=tmp_path)
    with pytest.raises(ss.ShaderError, match="'zz.glsl' not found"):
        ss.load_source("zz.glsl", search_dir=tmp_path)


def test_compile_error_names_file_and_line(egl_ctx, tmp_path):
    text = "#version 330\n#if defined VERTEX_SHADER\nvoid main() { gl_Position = vec4(0); }\n" \
           "#else\nout vec4 c;\nvoid main() { c = undefined_thing; }\n#endif\n"
    with pytest.raises(ss.ShaderError, match=r"broken.glsl:6"):
        ss.program(egl_ctx, "broken.glsl", text=text)


def test_programs_are_cached(egl_ctx):
    a = ss.program(egl_ctx, "gbuffer.glsl")
    assert ss.program(egl_ctx, "gbuffer.glsl") is a
