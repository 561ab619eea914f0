"""The compile cache's structure-keyed alias: a library saved under a
key loads without generating its C source again, computes what the compiled Function
computes (values and Jacobian), and a change of the code behind it changes the key."""

import casadi as ca
import numpy as np
import pytest

from ccl_opt import compile as cmod


@pytest.fixture
def cache(monkeypatch, tmp_path):
    monkeypatch.setenv("CCL_OPT_CACHE", str(tmp_path))
    monkeypatch.setattr(cmod, "_MEMO", {})
    return tmp_path


def _f(name="alias_probe"):
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 2)
    return ca.Function(name, [x, p], [ca.vertcat(ca.sin(x[0]) * p[0], x[1] * x[2] + p[1] ** 2)], ["x", "p"], ["y"])


def test_alias_loads_the_same_function_and_jacobian(cache):
    if cmod.compiler() is None:
        pytest.skip("no C compiler")
    assert cmod.load_alias("alias_probe", "k1") is None
    f = _f()
    g = cmod.compiled(f, jacobian=True, jacobian_wrt=(0,), alias="k1")
    assert (cache / "alias_probe_alias_k1.so").exists()
    cmod._MEMO.clear()
    h = cmod.load_alias("alias_probe", "k1")
    assert h is not None and cmod.is_compiled(h)
    x, p = np.array([0.3, -1.2, 2.0]), np.array([1.5, 0.7])
    np.testing.assert_array_equal(np.array(h(x, p)), np.array(g(x, p)))
    np.testing.assert_allclose(np.array(h(x, p)), np.array(f(x, p)), rtol=1e-15)
    Jh = h.jacobian()(x, p, h(x, p))
    Jf = f.jacobian()(x, p, f(x, p))
    np.testing.assert_allclose(np.array(Jh[0]), np.array(Jf[0]), rtol=1e-15)  # d y / d x
    assert cmod.load_alias("alias_probe", "another key") is None


def test_compiled_by_key_builds_once_per_key(cache, tmp_path):
    """The simulator's Functions (compiled_by_key): a later process (the memo cleared)
    loads the library under the structure key without calling build(); another key, or a
    changed source file, builds again; a build() of another name is refused."""
    if cmod.compiler() is None:
        pytest.skip("no C compiler")
    src = tmp_path / "writes_it.py"
    src.write_text("v = 1\n")
    calls = []

    def build():
        calls.append(1)
        return _f("keyed_probe")

    g = cmod.compiled_by_key("keyed_probe", build, (src,), "n=3")
    assert cmod.is_compiled(g) and len(calls) == 1
    cmod._MEMO.clear()
    h = cmod.compiled_by_key("keyed_probe", build, (src,), "n=3")
    assert len(calls) == 1  # found under its key: no symbolic build, no C generated
    x, p = np.array([0.3, -1.2, 2.0]), np.array([1.5, 0.7])
    np.testing.assert_array_equal(np.array(h(x, p)), np.array(_f()(x, p)))
    cmod.compiled_by_key("keyed_probe", build, (src,), "n=4")
    assert len(calls) == 2
    cmod._fingerprint.cache_clear()
    src.write_text("v = 2\n")
    cmod._MEMO.clear()
    cmod.compiled_by_key("keyed_probe", build, (src,), "n=3")
    assert len(calls) == 3
    with pytest.raises(ValueError, match="expected 'other_name'"):
        cmod.compiled_by_key("other_name", build, (src,), "n=3")


def test_source_fingerprint_follows_the_code(tmp_path):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    k0 = cmod.source_fingerprint(a, b)
    assert cmod.source_fingerprint(a, b) == k0
    a.write_text("x = 2\n")
    assert cmod.source_fingerprint(a, b) != k0


def test_no_alias_without_a_compiler(cache, monkeypatch):
    monkeypatch.setenv("CCL_OPT_NO_COMPILE", "1")
    assert cmod.load_alias("alias_probe", "k1") is None
    f = _f("alias_probe_vm")
    assert cmod.compiled(f, alias="k2") is f and not list(cache.glob("*alias*"))


def test_a_killed_build_folder_is_removed_by_the_next_build(cache):
    """A build killed mid-way (no finally ran) leaves its temporary folder in the cache;
    the next build removes it once it is older than STALE_BUILD_S, and leaves a young one."""
    import os
    import time

    if cmod.compiler() is None:
        pytest.skip("no C compiler")
    old, young = cache / "tmp_killed_build", cache / "tmp_running_build"
    for d in (old, young):
        d.mkdir()
        (d / "half.c").write_text("int x;\n")
    t = time.time() - 2 * cmod.STALE_BUILD_S
    os.utime(old, (t, t))
    cmod.compiled(_f("prune_probe"))
    assert not old.exists() and young.exists()


def _g(name="bundle_other"):
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 2)
    return ca.Function(name, [x, p], [ca.vertcat(ca.cos(x[2]) + p[1], x[0] * p[0])], ["x", "p"], ["y"])


def test_a_bundle_is_one_library_with_the_same_values(cache, tmp_path):
    """compiled_bundle: several Functions in one library (one gcc run; the simulator's
    chunks share their step Function), each loaded by its name with the values of the
    Function alone; compiled_bundle_by_key finds it under its key without build(), and
    refuses duplicate or unexpected names."""
    if cmod.compiler() is None:
        pytest.skip("no C compiler")
    f, g = _f("bundle_probe"), _g()
    bf, bg = cmod.compiled_bundle([f, g], "probe_bundle")
    assert cmod.is_compiled(bf) and cmod.is_compiled(bg)
    assert len(list(cache.glob("probe_bundle_*.so"))) == 1 and not list(cache.glob("bundle_probe_*.so"))
    x, p = np.array([0.3, -1.2, 2.0]), np.array([1.5, 0.7])
    np.testing.assert_array_equal(np.array(bf(x, p)), np.array(cmod.compiled(f)(x, p)))
    np.testing.assert_array_equal(np.array(bg(x, p)), np.array(cmod.compiled(g)(x, p)))
    np.testing.assert_allclose(np.array(bg(x, p)), np.array(g(x, p)), rtol=1e-15)
    with pytest.raises(ValueError, match="must differ"):
        cmod.compiled_bundle([f, _f("bundle_probe")], "probe_bundle_dup")
    src = tmp_path / "writes_them.py"
    src.write_text("v = 1\n")
    calls = []

    def build():
        calls.append(1)
        return [_f("bundle_probe"), _g()]

    names = ("bundle_probe", "bundle_other")
    cmod.compiled_bundle_by_key("keyed_bundle", names, build, (src,), "n=3")
    cmod._MEMO.clear()
    hf, hg = cmod.compiled_bundle_by_key("keyed_bundle", names, build, (src,), "n=3")
    assert len(calls) == 1
    np.testing.assert_array_equal(np.array(hg(x, p)), np.array(bg(x, p)))
    with pytest.raises(ValueError, match="expected"):
        cmod.compiled_bundle_by_key("keyed_bundle", ("bundle_probe", "third"), build, (src,), "n=3")


def test_prebuild_compiles_side_by_side_and_compiled_build_finds_them(cache, tmp_path):
    """prebuild: the libraries of several keyed builds compiled (gcc processes side by
    side), after which compiled_build finds each under its key without building it again
    and computes what the Function computes; a warm cache starts no gcc; wait=False
    returns first and wait() finishes."""
    if cmod.compiler() is None:
        pytest.skip("no C compiler")
    src = tmp_path / "writes_them.py"
    src.write_text("v = 1\n")
    calls = []

    def builder(name):
        def build():
            calls.append(name)
            return [_f(name)]
        return build

    bs = [cmod.Build(nm, (nm,), builder(nm), (src,), "k") for nm in ("pre_a", "pre_b")]
    pending = cmod.prebuild(bs, wait=False)
    assert len(pending._jobs) == 2
    pending.wait()
    pending.wait()  # idempotent
    assert calls == ["pre_a", "pre_b"] and not list(cache.glob("tmp*"))
    cmod._MEMO.clear()
    g = cmod.compiled_build(bs[1])[0]
    assert calls == ["pre_a", "pre_b"] and cmod.is_compiled(g)
    x, p = np.array([0.3, -1.2, 2.0]), np.array([1.5, 0.7])
    np.testing.assert_array_equal(np.array(g(x, p)), np.array(cmod.compiled(_f("pre_b"))(x, p)))
    assert not cmod.prebuild(bs)._jobs and calls == ["pre_a", "pre_b"]  # warm: nothing built or compiled
