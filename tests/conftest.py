"""Strict settings for every test: 64-bit floats and no implicit rank promotion."""

import os
import sys
import tempfile

# One compilation cache for the whole run, shared by the test workers and the subprocesses
# they start (the CLI tests, the notebooks): an executable compiled once is loaded after.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="flexjax-xla-"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

sys.path.insert(0, os.path.dirname(__file__))

# Gradient prices measured by the tests go to a cache of their own, not the user's.
os.environ.setdefault("FLEXJAX_CACHE_DIR", tempfile.mkdtemp(prefix="flexjax-cache-"))


# The slow tier also holds these tests of the fast tier's files: each compiles programs of its
# own (a reverse-mode gradient, a batch over host devices, a configuration no other test
# shares) and took more than 5 s on 2 cores. They run in CI with the rest of the slow tier;
# the fast tier keeps a cheaper test of each file's property (``-m "not slow"``).
SLOW_VARIANTS = frozenset({
    "test_a_resume_refused_for_its_price_names_the_price",
    "test_ablations_are_the_baselines_bit_for_bit",
    "test_baselines_respect_the_budget",
    "test_batch_of_schedules_equals_single_runs",
    "test_batched_equals_loop_of_single_runs",
    "test_chatter_of_a_run_equals_its_series_and_enters_the_objective",
    "test_chunked_equals_unchunked",
    "test_concrete_calls_compile_without_checkpoints_and_agree_with_them",
    "test_constant_schedule_is_the_constant_gains[pd_mu-gl]",
    "test_constant_schedule_is_the_constant_gains[pd_mu-soe]",
    "test_constant_schedule_is_the_constant_gains[pi_lambda_d_mu-gl]",
    "test_constant_schedule_is_the_constant_gains[pi_lambda_d_mu-soe]",
    "test_contact_schedule_of_L_is_L_free_and_L_contact",
    "test_corrupt_sweep_checkpoint",
    "test_divergence_is_flagged_and_isolated",
    "test_divergent_scenarios_are_penalised_not_averaged",
    "test_exact_model_gradient_matches_tiny_differences[e_p_deg]",
    "test_figures_and_robustness_record_the_file",
    "test_gradient_in_g_at_zero_is_that_of_the_full_model",
    "test_gradient_matches_central_differences",
    "test_gradient_methods_charge_gradients_and_keep_the_budget[method0]",
    "test_gradient_of_knots_matches_finite_differences",
    "test_grouped_checkpoints_change_neither_values_nor_gradients",
    "test_leaving_zero_terms_out_changes_nothing_but_rounding[pd]",
    "test_leaving_zero_terms_out_changes_nothing_but_rounding[pi_lambda_d_mu]",
    "test_measured_price_is_the_ratio_of_the_timed_calls",
    "test_peer_equals_reference[pd]",
    "test_plant_converges_at_fourth_order",
    "test_repeated_call_is_bitwise_identical",
    "test_reported_study_J_is_what_a_fresh_simulate_of_its_params_file_gives[scheduled_pd_mu]",
    "test_robustness_counts_diverged_and_keeps_them_out",
    "test_scan_equals_numpy_reference[pd_mu-True-9.8-None-hybrid]",
    "test_scan_equals_numpy_reference[pi_lambda_d_mu-False-0.0-None-hybrid]",
    "test_scan_equals_numpy_reference[pi_lambda_d_mu-True-0.0-1000-hybrid]",
    "test_scan_equals_numpy_reference[pi_lambda_d_mu-True-0.0-None-hybrid]",
    "test_scan_equals_numpy_reference[pi_lambda_d_mu-True-9.8-250-hybrid]",
    "test_scan_equals_numpy_reference[pi_lambda_d_mu-True-9.8-None-hybrid]",
    "test_sharded_over_four_host_devices_equals_unsharded",
    "test_smoothed_model_gradient_matches_central_differences[e_p_deg]",
    "test_specialised_peer_is_the_plain_one_where_g_and_alpha_are_zero[pd]",
    "test_step_check_halves_the_plant_step_and_reports_the_controller_period",
    "test_step_response_against_closed_form_and_gl[0.5]",
    "test_table3_json_in_process",
    "test_the_objective_pins_the_zeros_of_its_scenarios",
    "test_time_schedule_matches_the_reference[pi_lambda_d_mu]",
    "test_toy_operator_equals_gl_and_the_reference[pd_mu-500]",
})  # fmt: skip


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.nodeid.split("::", 1)[-1] in SLOW_VARIANTS:
            item.add_marker(pytest.mark.slow)
