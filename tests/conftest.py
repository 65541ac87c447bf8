"""Variant fixtures in the manner of Mitsuba's own src/conftest.py.

Each fixture sets a variant and skips the test where that variant is not built
into this Mitsuba or has no device (cuda_* without a GPU, llvm_* without a
usable LLVM library).
"""

import gc

import drjit as dr
import mitsuba as mi
import pytest

import fakefur_mi

RGB = ['scalar_rgb', 'llvm_ad_rgb', 'cuda_ad_rgb']
ALL = ['scalar_rgb', 'scalar_spectral', 'llvm_ad_rgb', 'llvm_ad_spectral', 'llvm_ad_mono',
       'cuda_ad_rgb', 'cuda_ad_spectral', 'cuda_ad_mono']
JIT_RGB = ['llvm_ad_rgb', 'cuda_ad_rgb']


def set_variant_or_skip(variant):
    if variant not in mi.variants():
        pytest.skip(f'variant {variant} is not built into this Mitsuba')
    if variant.startswith('cuda_') and not dr.has_backend(dr.JitBackend.CUDA):
        pytest.skip(f'{variant}: no CUDA device')
    if variant.startswith('llvm_'):
        problem = fakefur_mi.llvm_problem()
        if problem:
            pytest.skip(f'{variant}: {problem}')
    mi.set_variant(variant)
    return variant


def _make(name, variants):
    @pytest.fixture(params=variants, name=name)
    def fixture(request):
        return set_variant_or_skip(request.param)
    return fixture


variants_all = _make('variants_all', ALL)
variants_all_rgb = _make('variants_all_rgb', RGB)
variants_jit_rgb = _make('variants_jit_rgb', JIT_RGB)
variant_scalar_rgb = _make('variant_scalar_rgb', ['scalar_rgb'])
variant_llvm_ad_rgb = _make('variant_llvm_ad_rgb', ['llvm_ad_rgb'])


@pytest.fixture(autouse=True)
def _chi2_writes_to_tmp(request, tmp_path, monkeypatch):
    """mitsuba.chi2 writes chi2_data.py into the working directory: keep it out of the tree."""
    if 'chi2' in request.node.name:
        monkeypatch.chdir(tmp_path)


@pytest.fixture(autouse=True)
def _collect_between_tests():
    """Collect the garbage of the tests before, as Mitsuba's own conftest clears Dr.Jit's
    registry after each test: a plugin stays in that registry while it lives, and Dr.Jit
    traces every registered BSDF into each later call on BSDFs. Objects in reference
    cycles (a View and its controls) otherwise lived on into the next tests: after
    test_view's layer test, test_fit's fits ran 4.5x slower. (Before the test, since
    pytest lets go of a test's fixture values only after its teardown.)"""
    gc.collect()
    yield
