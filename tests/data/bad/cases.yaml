# Bad-input corpus: every case is refused with one clear line on stderr and a non-zero exit (CLIs), or a
# counted rejection with its reason (Zenoh messages), and nothing already written changes.
# Run by tests/test_bad_inputs.py.
#
# Fields:
#   id       test id
#   argv     python -m <argv...>; placeholders: {bad} this directory, {run} the finished run directory
#            ({run} is a damaged copy when `damage` is given), {out} a path that must still not exist
#            afterwards, {pub} / {other_pub} / {priv} signing keys, {bundle} a valid signed go2 bundle,
#            {store} a go2 store with that bundle installed, {case} the case's scratch directory
#   expect   text the one stderr line must contain (case-insensitive)
#   damage   edits applied to a copy of the run (or bundle) before the call:
#              [op, path-glob, arg]  op: truncate (keep arg bytes), write (replace with text arg),
#              delete, flip (xor one byte at offset arg), json (set key path arg[0] to arg[1])
#   bundle_damage  the same, applied to members of a copy of {bundle} (a tar)
#   message  file of raw bytes delivered on the go2 obs key; `reason` is the counted rejection

# ---------------------------------------------------------------- configs: league.run
- {id: cfg_unknown_top_key, argv: [league.run, --config, "{bad}/cfg_unknown_top_key.yaml", --local, --run-dir, "{out}"], expect: leage}
- {id: cfg_unknown_nested_key, argv: [league.run, --config, "{bad}/cfg_unknown_nested_key.yaml", --local, --run-dir, "{out}"], expect: learner.lrr}
- {id: cfg_wrong_type, argv: [league.run, --config, "{bad}/cfg_wrong_type.yaml", --local, --run-dir, "{out}"], expect: learner.lr}
- {id: cfg_beta_zero, argv: [league.run, --config, "{bad}/cfg_beta_zero.yaml", --local, --run-dir, "{out}"], expect: beta}
- {id: cfg_one_region, argv: [league.run, --config, "{bad}/cfg_one_region.yaml", --local, --run-dir, "{out}"], expect: num_regions}
- {id: cfg_timestep_not_dividing, argv: [league.run, --config, "{bad}/cfg_timestep_not_dividing.yaml", --local, --run-dir, "{out}"], expect: physics_dt}
- {id: cfg_yaml_syntax, argv: [league.run, --config, "{bad}/cfg_yaml_syntax.yaml", --local, --run-dir, "{out}"], expect: cfg_yaml_syntax.yaml}
- {id: cfg_top_level_list, argv: [league.run, --config, "{bad}/cfg_top_level_list.yaml", --local, --run-dir, "{out}"], expect: cfg_top_level_list.yaml}
- {id: cfg_lr_nan, argv: [league.run, --config, "{bad}/cfg_lr_nan.yaml", --local, --run-dir, "{out}"], expect: learner.lr}
- {id: cfg_negative_iterations, argv: [league.run, --config, "{bad}/cfg_negative_iterations.yaml", --local, --run-dir, "{out}"], expect: league.iterations}
- {id: cfg_missing_estimator, argv: [league.run, --config, "{bad}/cfg_missing_estimator.yaml", --local, --run-dir, "{out}"], expect: estimator}
- {id: cfg_section_is_scalar, argv: [league.run, --config, "{bad}/cfg_section_is_scalar.yaml", --local, --run-dir, "{out}"], expect: workers}
- {id: cfg_binary_garbage, argv: [league.run, --config, "{bad}/cfg_binary_garbage.yaml", --local, --run-dir, "{out}"], expect: cfg_binary_garbage.yaml}
- {id: cfg_missing_file, argv: [league.run, --config, "{bad}/no-such-config.yaml", --local, --run-dir, "{out}"], expect: no-such-config.yaml}
# ---------------------------------------------------------------- configs: analysis.dicmap, learners.estimator
- {id: dicmap_eta_one, argv: [analysis.dicmap, --config, "{bad}/cfg_dicmap_eta_one.yaml", --out, "{out}"], expect: dicmap.eta}
- {id: dicmap_one_lead, argv: [analysis.dicmap, --config, "{bad}/cfg_dicmap_one_lead.yaml", --out, "{out}"], expect: branch_leads_s}
- {id: dicmap_bad_override, argv: [analysis.dicmap, --out, "{out}", dicmap.nominal_episodes=1], expect: nominal_episodes}
- {id: estimator_zero_epochs, argv: [learners.estimator, --config, "{bad}/cfg_estimator_zero_epochs.yaml", --out, "{out}", --data, "{bad}/estimator_data_no_labels.npz"], expect: estimator_epochs}
- {id: estimator_data_not_npz, argv: [learners.estimator, --config, configs/smoke.yaml, --out, "{out}", --data, "{bad}/estimator_data_not_npz.npz"], expect: estimator_data_not_npz.npz}
- {id: estimator_data_no_labels, argv: [learners.estimator, --config, configs/smoke.yaml, --out, "{out}", --data, "{bad}/estimator_data_no_labels.npz"], expect: labels}
- {id: estimator_data_label_mismatch, argv: [learners.estimator, --config, configs/smoke.yaml, --out, "{out}", --data, "{bad}/estimator_data_label_mismatch.npz"], expect: labels}
- {id: estimator_data_missing, argv: [learners.estimator, --config, configs/smoke.yaml, --out, "{out}", --data, "{bad}/no-such-data.npz"], expect: no-such-data.npz}
# ---------------------------------------------------------------- CLI arguments
- {id: run_no_config, argv: [league.run, --local], expect: --config}
- {id: run_resume_with_config, argv: [league.run, --resume, "{run}", --config, configs/smoke.yaml], expect: --resume}
- {id: run_override_without_equals, argv: [league.run, --config, configs/smoke.yaml, --local, --run-dir, "{out}", learner.lr], expect: learner.lr}
- {id: run_override_unknown_key, argv: [league.run, --config, configs/smoke.yaml, --local, --run-dir, "{out}", foo.bar=1], expect: foo}
- {id: run_stop_after_not_int, argv: [league.run, --config, configs/smoke.yaml, --local, --run-dir, "{out}", --stop-after, soon], expect: --stop-after}
- {id: run_dir_exists, argv: [league.run, --config, configs/smoke.yaml, --local, --run-dir, "{run}"], expect: "{run}"}
- {id: resume_no_such_dir, argv: [league.run, --resume, "{case}/no-such-run", --local], expect: no-such-run}
- {id: resume_not_a_run, argv: [league.run, --resume, "{case}", --local], expect: not a run directory}
- {id: resume_bad_override, argv: [league.run, --resume, "{run}", --local, learner.lr=-1], expect: learner.lr}
- {id: evaluate_zero_episodes, argv: [league.evaluate, "{run}", --episodes, "0", --local], expect: --episodes}
- {id: evaluate_unknown_member, argv: [league.evaluate, "{run}", --responder, "99", --episodes, "2", --local], expect: "--responder '99'"}
- {id: exploit_zero_iterations, argv: [league.exploit, "{run}", --iterations, "0", --local], expect: --iterations}
- {id: figures_not_a_run, argv: [league.figures, "{case}"], expect: "{case}"}
# ---------------------------------------------------------------- checkpoints
- id: ckpt_all_truncated
  argv: [league.run, --resume, "{run}", --local]
  damage: [[truncate, "checkpoints/*/run.json", 5]]
  expect: no complete checkpoint
- id: ckpt_all_bit_flipped
  argv: [league.run, --resume, "{run}", --local]
  damage: [[flip, "checkpoints/*/learner-initiator.safetensors", 100]]
  expect: no complete checkpoint
- id: ckpt_manifest_garbage
  argv: [league.run, --resume, "{run}", --local]
  damage: [[write, "checkpoints/*/MANIFEST.json", "{not json"]]
  expect: no complete checkpoint
- id: ckpt_dir_gone
  argv: [league.run, --resume, "{run}", --local]
  damage: [[delete, "checkpoints", null]]
  expect: no complete checkpoint
- id: ckpt_only_tmp
  argv: [league.run, --resume, "{run}", --local]
  damage: [[rename_tmp, "checkpoints/ckpt-*", null]]
  expect: no complete checkpoint
# ---------------------------------------------------------------- pool members
- id: pool_member_json_missing
  argv: [league.run, --resume, "{run}", --local]
  damage: [[delete, "pool/responder-0001.json", null]]
  expect: responder
- id: pool_member_weights_truncated
  argv: [league.evaluate, "{run}", --responder, "1", --initiator, nominal, --episodes, "2", --local]
  damage: [[truncate, "pool/responder-0001.safetensors", 40]]
  expect: responder-0001
- id: pool_member_json_garbage
  argv: [league.evaluate, "{run}", --responder, "1", --initiator, nominal, --episodes, "2", --local]
  damage: [[write, "pool/responder-0001.json", "{]"]]
  expect: responder-0001
- id: pool_member_wrong_id
  argv: [league.evaluate, "{run}", --responder, "1", --initiator, nominal, --episodes, "2", --local]
  damage: [[json, "pool/responder-0001.json", [member_id, 7]]]
  expect: responder-0001
- id: exploit_member_corrupt
  argv: [league.exploit, "{run}", --iterations, "1", --episodes, "2", --local]
  damage: [[truncate, "pool/initiator-000*.safetensors", 40]]
  expect: "weights file"
- id: pool_payoffs_garbage
  argv: [league.evaluate, "{run}", --episodes, "2", --local]
  damage: [[write, "pool/payoffs.json", "[1, 2"]]
  expect: payoffs.json
- id: export_member_missing
  argv: [deploy.bundle, export, --member, "{run}/pool/responder-0099", --key, "{priv}", --version, "2", --out, "{out}"]
  expect: responder-0099
- id: export_member_tampered
  argv: [deploy.bundle, export, --member, "{run}/pool/responder-0002", --key, "{priv}", --version, "2", --out, "{out}"]
  damage: [[flip, "pool/responder-0002.safetensors", 200]]
  expect: responder-0002
# ---------------------------------------------------------------- deploy bundles
- {id: bundle_not_a_tar, argv: [deploy.bundle, verify, --bundle, "{bad}/bundle_not_a_tar.tar", --pubkey, "{pub}"], expect: bundle_not_a_tar.tar}
- {id: bundle_no_manifest, argv: [deploy.bundle, verify, --bundle, "{bad}/bundle_no_manifest.tar", --pubkey, "{pub}"], expect: manifest}
- {id: bundle_path_traversal, argv: [deploy.bundle, verify, --bundle, "{bad}/bundle_path_traversal.tar", --pubkey, "{pub}"], expect: ../evil.json}
- {id: bundle_manifest_garbage, argv: [deploy.bundle, verify, --bundle, "{bad}/bundle_manifest_garbage.tar", --pubkey, "{pub}"], expect: manifest}
- {id: bundle_wrong_key, argv: [deploy.bundle, verify, --bundle, "{bundle}", --pubkey, "{other_pub}"], expect: signed by key}
- {id: bundle_wrong_robot, argv: [deploy.bundle, verify, --bundle, "{bundle}", --pubkey, "{pub}", --robot, g1], expect: g1}
- id: bundle_weights_tampered
  argv: [deploy.bundle, verify, --bundle, "{bundle}", --pubkey, "{pub}"]
  bundle_damage: [[flip, policy.safetensors, 300]]
  expect: does not match the signed hash
- id: bundle_manifest_tampered
  argv: [deploy.bundle, verify, --bundle, "{bundle}", --pubkey, "{pub}"]
  bundle_damage: [[json, manifest.json, [version, 99]]]
  expect: signature does not match
- {id: install_same_version, argv: [deploy.bundle, install, --bundle, "{bundle}", --pubkey, "{pub}", --store, "{store}"], expect: same version}
- {id: install_not_a_tar, argv: [deploy.bundle, install, --bundle, "{bad}/bundle_not_a_tar.tar", --pubkey, "{pub}", --store, "{store}"], expect: bundle_not_a_tar.tar}
- {id: install_wrong_key, argv: [deploy.bundle, install, --bundle, "{bundle}", --pubkey, "{other_pub}", --store, "{store}"], expect: signed by key}
- {id: pubkey_garbage, argv: [deploy.bundle, verify, --bundle, "{bundle}", --pubkey, "{bad}/cfg_binary_garbage.yaml"], expect: cfg_binary_garbage.yaml}
# ---------------------------------------------------------------- Zenoh messages (delivered on penalty/go2/obs)
- {id: msg_empty, message: msg_empty.bin, reason: short}
- {id: msg_truncated_header, message: msg_truncated_header.bin, reason: short}
- {id: msg_bad_magic, message: msg_bad_magic.bin, reason: bad_magic}
- {id: msg_bad_version, message: msg_bad_version.bin, reason: bad_version}
- {id: msg_unknown_kind, message: msg_unknown_kind.bin, reason: bad_kind}
- {id: msg_wrong_kind, message: msg_wrong_kind.bin, reason: wrong_kind}
- {id: msg_count_too_large, message: msg_count_too_large.bin, reason: too_long}
- {id: msg_length_mismatch, message: msg_length_mismatch.bin, reason: bad_length}
- {id: msg_nan_stamp, message: msg_nan_stamp.bin, reason: nan}
- {id: msg_inf_value, message: msg_inf_value.bin, reason: nan}
