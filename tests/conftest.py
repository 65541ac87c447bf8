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


# The quick tier: `pytest -m "not slow"` leaves out the tests that took 15 s or more
# in the last full run on 2 cores (docs/testing.md); each name matches a test function
# and all its parameters. The whole suite (`pytest`) runs them all.
SLOW = {
    'test_conventions.py': ['test_light_tracing_matches_path_tracing'],
    'test_layer_export.py': ['test_plain_mitsuba_renders_the_written_layer'],
    'test_view.py': ['test_frozen_frames_follow_every_control'],
    'test_fakefur.py': ['test_gradient_matches_finite_difference', 'test_gradients',
                        'test_sample_weight_and_pdf', 'test_hard_cases_finite'],
    'test_layer.py': ['test_xml_and_python_scenes_get_the_layer',
                      'test_rays_that_reach_the_skin_see_exactly_the_coat',
                      'test_the_layer_grows_over_mitsubas_rectangle',
                      'test_a_layered_scene_is_freed_after_a_gradient_through_it',
                      'test_a_non_absorbing_layer_returns_all_light_in_a_white_furnace',
                      'test_the_interior_renders_as_the_coat_alone',
                      'test_hair_events_sample_as_eval_and_pdf_say',
                      'test_the_rim_is_as_bright_as_strands',
                      'test_over_curved_skin_the_layer_is_as_high_as_the_hairs_climb'],
    'test_package.py': ['test_wheel_ships_the_scenes'],
    'test_cli.py': ['test_render_writes_its_png_in_mono_and_spectral_variants',
                    'test_define_and_python_scene', 'test_figures'],
    'test_regression.py': ['test_scene_matches_reference'],
    'test_hybrid.py': ['test_the_halves_agree_under_multiple_scattering',
                       'test_the_option_is_the_split_of_hybrid_scene'],
    'test_variants.py': ['test_every_option_renders_in_every_variant'],
    'test_curvature.py': ['test_gradient_over_curved_skin_matches_finite_differences'],
    'test_scenes.py': ['test_figures_read_as_the_strands_of_their_coat_do'],
    'test_hybrid_strands.py': ['test_the_hybrid_renders_in_a_scalar_variant'],
    'test_fit.py': ['test_recovers_known_parameters', 'test_fits_a_bitmap_hair_colour',
                    'test_fit_command', 'test_recovers_on_a_scene_it_was_not_tuned_on',
                    'test_recovers_kd_with_the_colour_known',
                    'test_more_views_pin_down_a_weak_exponent',
                    'test_the_global_stage_reaches_a_highlight_from_its_wrong_side',
                    'test_report_intervals_cover_the_truth',
                    'test_views_of_a_scene_with_an_unnamed_shape'],
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.originalname in SLOW.get(item.path.name, ()):
            item.add_marker(pytest.mark.slow)

