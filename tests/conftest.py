import pytest

from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario

# The `slow` marker (pyproject.toml). `pytest -m "not slow"` is the contributors'
# fast loop (under two minutes on an unloaded 2-core machine); plain `pytest`,
# which `make test` runs, still runs everything. A test is slow when
#   - its module is in SLOW_MODULES (closed-loop Drake episodes, a browser,
#     Ray, the hardware doubles, the packaging build),
#   - it uses a fixture in SLOW_FIXTURES (a Ray cluster, Chromium, franky-sim,
#     oracle demonstrations recorded for the module),
#   - it is named in SLOW_TESTS (a heavy test in a module that is otherwise
#     quick: more than about a second and a half on an unloaded machine). A
#     function's name makes every case of it slow; `name[case]` only that case,
#     where the other cases already check the same rule in the fast loop, or
#   - it carries `@pytest.mark.slow` itself.
# Every module keeps at least one test in the fast loop, so a contributor's
# loop still touches each room. A new test that runs Drake episodes longer than
# a few seconds, starts the CLI in a process to play or stop episodes, drives a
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
                      "test_the_linear_2cm_step_matches_the_simulation_at_home",
                      "test_the_shipped_franka_box_is_reached_and_its_weak_cells_are_far_out",
                      "test_a_cell_the_piper_reaches_only_through_itself_is_called_self_collision",
                      "test_under_damped_scenario_fails_the_command_with_a_report"},
    "test_dataset": {"test_collect_keeps_successes_and_resumes"},
    "test_episode_files": {"test_stats_on_a_damaged_row_through_the_cli",
                           "test_the_rollouts_export_does_not_copy_etc_passwd"},
    "test_endpoints": {"test_the_cap_holds_across_processes",
                       "test_the_cache_written_by_two_processes_at_once_stays_readable"},
    "test_eval": {"test_ctrl_c_keeps_finished_rows_and_resumes", "test_two_workers_give_the_same_rows",
                  "test_cli_oracle_succeeds", "test_resume_reruns_only_what_is_missing",
                  "test_rows_seeds_and_episode_folders", "test_retry_errors_runs_the_error_rows_again",
                  "test_policies_that_would_share_a_folder_are_refused_across_runs"},
    "test_exit_codes": {"test_sim_whose_model_server_fails_exits_with_its_own_code[not_json]"},
    "test_gumi": {"test_two_arm_policy_mode_take_over_and_hand_back", "test_off_loopback_needs_the_token",
                  "test_ctrl_c_closes_the_open_episode_and_exits_130", "test_http_mark_discard_and_new",
                  "test_two_arm_rig_over_http", "test_two_arm_rig_refuses_unknown_arms"},  # a second GUMI
    "test_gumi_limits": {"test_both_paths_refuse_the_same_bad_fields_and_change_nothing",
                         "test_stop_signals_close_the_episode_and_exit_128_plus_n"},
    "test_library_api": {"test_the_readmes_python_example_runs"},
    "test_oracle_held_turn": {"test_a_carry_the_wrist_limit_leaves_no_path_turns_the_object_round[0.015]"},
    "test_plugin_option": {"test_every_command_refuses_an_unknown_plugin_before_anything_runs"},
    "test_progress_lines": {"test_collect_off_a_terminal_names_each_finished_episode",
                            "test_dataset_export_says_each_stage_and_counts_the_episodes[lerobot]",
                            "test_dataset_export_says_each_stage_and_counts_the_episodes[sft]"},
    "test_protocol": {"test_a_run_folder_from_before_the_protocol_was_recorded_stopped_on_success",
                      "test_rows_of_the_other_protocol_in_results_are_refused",
                      "test_the_step_cap_is_a_failure_even_where_the_predicate_holds"},
    "test_reliability": {"test_eval_on_a_full_disk_stops_with_one_error",
                         "test_eval_sigterm_stops_workers_and_says_how_to_resume",
                         "test_sim_under_a_file_size_limit_stops_with_one_error",
                         "test_two_runs_on_one_folder_one_gets_a_clear_error",
                         "test_recorders_started_at_one_instant_claim_the_folder_once",
                         "test_sim_stop_signal_closes_the_episode",
                         "test_sim_on_a_full_disk_stops_with_one_error"},
    "test_reliability_servers": {"test_eval_workers_exit_when_their_parent_is_killed",
                                 "test_an_outage_in_eval_is_an_error_row_that_retry_errors_reruns",
                                 "test_an_echoed_key_is_redacted_from_everything_an_eval_records",
                                 "test_without_a_parent_death_signal_the_watchdog_ends_the_worker"},
    "test_safety_ranges": {"test_a_safety_field_past_its_upper_bound_is_refused_and_named"},
    "test_scenario_layers": {"test_eval_and_collect_run_their_trials_with_the_override"},
    "test_station": {"test_a_private_xvfb_gives_gl_and_vtk_the_same_scene",
                     "test_renderer_choice_without_a_display",
                     "test_the_table_top_is_a_half_space_on_the_world"},
    "test_step_lines": {"test_a_write_failure_before_any_step_does_not_claim_saved_steps"},
    # signal bursts at CLI sims, eval pools and collect; the hung cleanup stays quick
    "test_stop_bursts": {"test_sim_cleanup_outlives_a_burst_of_stop_signals",
                         "test_sim_stopped_while_it_writes_its_end_keeps_a_whole_folder",
                         "test_eval_pool_stops_whole_after_a_burst",
                         "test_dataset_collect_exits_with_the_signal_it_got",
                         "test_a_stop_signal_long_after_the_first_ends_a_hung_cleanup[rig-command]"},
    "test_suites_paper": {"test_the_2cm_arm_moves_by_2cm_in_the_episode"},
    "test_tasks_xiangqi": {"test_the_cue_reaches_the_policy_only_under_its_condition"},
    "test_train_guards": {"test_resume_says_and_records_what_changes_nothing_it_computes",
                          "test_the_resume_rule_on_the_command_line",
                          "test_resume_with_accept_changes_continues_and_records_each_change"},
    "test_train_samples": {"test_samples_that_disagree_on_the_views_are_refused_naming_an_episode_of_each",
                           "test_a_dataset_without_any_image_is_refused"},
    # 13- to 16-unit Piper episodes traced at every plant step; the start outside the box stays quick
    "test_unit_path": {"test_a_unit_whose_ik_flips_the_wrist_is_blocked_and_the_path_stays_in_the_box",
                       "test_random_units_keep_the_tool_in_the_box_at_every_plant_step"},
    "test_variations": {"test_visual_variation_changes_the_image_and_nothing_in_the_physics[lighting]",
                        "test_visual_variation_changes_the_image_and_nothing_in_the_physics[viewpoint]"},
    "test_video": {"test_a_stop_signal_at_any_line_of_the_video_path_leaves_it_whole",
                   "test_a_video_write_that_fails_during_the_episode_stops_it_whole"},
    "test_vlm_flags": {"test_an_unreadable_demo_video_is_one_error_line_before_anything_runs[argv0]"},
    "test_yaml_limits": {"test_every_loader_refuses_a_bomb_in_well_under_a_second",
                         "test_the_cli_names_the_bomb_file_in_one_error_line"},
}


@pytest.hookimpl(tryfirst=True)     # before `-m` deselects
def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.path.stem
        name = getattr(item, "originalname", item.name)
        named = SLOW_TESTS.get(module, ())
        if (module in SLOW_MODULES or name in named or item.name in named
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
