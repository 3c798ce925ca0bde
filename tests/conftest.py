import pytest

from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario

# The `slow` marker (pyproject.toml). `pytest -m "not slow"` is the contributors'
# fast loop (about two minutes on an unloaded 2-core machine); plain `pytest`,
# which `make test` runs, still runs everything. A test is slow when
#   - its module is in SLOW_MODULES (closed-loop Drake episodes, a browser,
#     Ray, the hardware doubles, the packaging build),
#   - it uses a fixture in SLOW_FIXTURES (a Ray cluster, Chromium, franky-sim,
#     oracle demonstrations recorded for the module),
#   - its function is named in SLOW_TESTS (a heavy test in a module that is
#     otherwise quick: more than about a second and a half on an unloaded
#     machine; parametrized tests are named once, every case is slow), or
#   - it carries `@pytest.mark.slow` itself.
# A new test that runs Drake episodes longer than a few seconds, drives a
# browser, starts Ray or talks to a hardware double is slow: mark it (or add its
# name here). `pytest -m "not slow" --durations=20` shows what to mark next.
SLOW_MODULES = {
    "test_closed_loop", "test_vlm_closed_loop", "test_capability", "test_dual_rig",
    "test_piper", "test_vlm_agilex", "test_gym_env", "test_train_policy",  # closed loop
    "test_gumi_browser", "test_gumi_hardware",                                # Chromium
    "test_engines",                                                           # Ray
    "test_hardware_franka", "test_hardware_piper", "test_hardware_station",   # hardware doubles
    "test_safety_projection",
    "test_packaging",                                                         # sdist and wheel
}
SLOW_FIXTURES = {"cluster", "browser", "sim",     # Ray, Chromium, franky-sim
                 "demos", "episodes_root"}       # module fixtures that record oracle episodes
SLOW_TESTS = {
    "test_analysis": {"test_the_pipers_linear_model_follows_its_loop_and_with_the_ik_ramp_the_whole_stack",
                      "test_the_linear_2cm_step_matches_the_simulation_at_home"},
    "test_dataset": {"test_collect_keeps_successes_and_resumes"},
    "test_eval": {"test_ctrl_c_keeps_finished_rows_and_resumes", "test_two_workers_give_the_same_rows",
                  "test_cli_oracle_succeeds", "test_resume_reruns_only_what_is_missing",
                  "test_rows_seeds_and_episode_folders"},
    "test_gumi": {"test_two_arm_policy_mode_take_over_and_hand_back"},
    "test_gumi_limits": {"test_both_paths_refuse_the_same_bad_fields_and_change_nothing"},
    "test_library_api": {"test_the_readmes_python_example_runs"},
    "test_plugin_option": {"test_every_command_refuses_an_unknown_plugin_before_anything_runs"},
    "test_reliability": {"test_eval_on_a_full_disk_stops_with_one_error",
                         "test_eval_sigterm_stops_workers_and_says_how_to_resume",
                         "test_sim_under_a_file_size_limit_stops_with_one_error"},
    "test_reliability_servers": {"test_eval_workers_exit_when_their_parent_is_killed",
                                 "test_an_outage_in_eval_is_an_error_row_that_retry_errors_reruns"},
    "test_safety_ranges": {"test_a_safety_field_past_its_upper_bound_is_refused_and_named"},
    "test_station": {"test_a_private_xvfb_gives_gl_and_vtk_the_same_scene",
                     "test_renderer_choice_without_a_display"},
    "test_train_guards": {"test_resume_says_and_records_what_changes_nothing_it_computes",
                          "test_the_resume_rule_on_the_command_line",
                          "test_resume_with_accept_changes_continues_and_records_each_change"},
    "test_train_samples": {"test_samples_that_disagree_on_the_views_are_refused_naming_an_episode_of_each",
                           "test_a_dataset_without_any_image_is_refused"},
    "test_yaml_limits": {"test_every_loader_refuses_a_bomb_in_well_under_a_second",
                         "test_the_cli_names_the_bomb_file_in_one_error_line"},
}


@pytest.hookimpl(tryfirst=True)     # before `-m` deselects
def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.path.stem
        name = getattr(item, "originalname", item.name)
        if (module in SLOW_MODULES or name in SLOW_TESTS.get(module, ())
                or SLOW_FIXTURES & set(getattr(item, "fixturenames", ()))):
            item.add_marker(pytest.mark.slow)


@pytest.fixture
def scenario():
    return load_scenario(DEFAULT_SCENARIO)


@pytest.fixture(scope="module")
def cluster():
    """One Ray of this machine for the module (2 CPUs); its address, for a
    second driver. Ray loads only for the modules that ask for it."""
    import ray
    context = ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING",
                       object_store_memory=256 * 2**20)
    yield context.address_info["gcs_address"]
    ray.shutdown()
