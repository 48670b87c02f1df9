add_executable(test_cli config_test.cpp time_series_test.cpp transfer_function_file_test.cpp)
target_link_libraries(test_cli PRIVATE tessera_cli_config Catch2::Catch2WithMain tessera_warnings)
target_compile_definitions(test_cli PRIVATE TESSERA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(test_cli PROPERTIES TIMEOUT 60)

# End-to-end: the real binary, real files, exit codes and messages.
set(_expect ${CMAKE_CURRENT_SOURCE_DIR}/expect.sh)
set(_bin $<TARGET_FILE:tessera>)
set(_cfg ${CMAKE_CURRENT_SOURCE_DIR}/configs)
set(_work ${CMAKE_CURRENT_BINARY_DIR}/work)
file(MAKE_DIRECTORY ${_work})
function(tessera_cli_test name code pattern)
  add_test(NAME cli.${name} COMMAND bash ${_expect} ${code} "${pattern}" ${_bin} ${ARGN})
  set_tests_properties(cli.${name} PROPERTIES TIMEOUT 60 WORKING_DIRECTORY ${_work})
endfunction()

tessera_cli_test(missing_config 2 "nope.toml: config file not found" render nope.toml)
# A FIFO as the config or the transfer function file is refused instead of blocking the read.
add_test(NAME cli.fifo_config_is_refused
  COMMAND bash ${_expect} 2 "fifo.toml: is not a regular file" bash -c "rm -f fifo.toml && mkfifo fifo.toml && exec timeout 20 $<TARGET_FILE:tessera> render fifo.toml")
set_tests_properties(cli.fifo_config_is_refused PROPERTIES TIMEOUT 60 WORKING_DIRECTORY ${_work})
add_test(NAME cli.fifo_transfer_function_is_refused
  COMMAND bash ${_expect} 2 "fifo_tf.json: is not a regular file" bash -c "rm -f fifo_tf.json && mkfifo fifo_tf.json && exec timeout 20 $<TARGET_FILE:tessera> render ${_cfg}/tiny.toml --set 'transfer_function.file=\"${_work}/fifo_tf.json\"'")
set_tests_properties(cli.fifo_transfer_function_is_refused PROPERTIES TIMEOUT 60 WORKING_DIRECTORY ${_work})
tessera_cli_test(missing_volume_file 2 "missing_9x9x9_uint8.raw: cannot open" render ${_cfg}/missing_file.toml)
tessera_cli_test(volume_size_mismatch 2 "file size is 100 bytes; expected 729" render ${_cfg}/size_mismatch.toml)
tessera_cli_test(unknown_key 2 "unknown_key.toml:7:1: unknown key camera.fovv_deg" render ${_cfg}/unknown_key.toml)
tessera_cli_test(wrong_type 2 "wrong_type.toml:5:9: image.width = \"wide\" is a string; expected an integer" render ${_cfg}/wrong_type.toml)
tessera_cli_test(block_size_zero 2 "--set decomposition.block_size=\\[0,64,64\\]: decomposition.block_size = \\[0, 64, 64\\]; expected positive integers"
  render ${_cfg}/tiny.toml --set decomposition.block_size=[0,64,64])
tessera_cli_test(block_size_negative 2 "decomposition.block_size = \\[-8, 64, 64\\]; expected positive integers"
  render ${_cfg}/tiny.toml --set decomposition.block_size=[-8,64,64])
tessera_cli_test(tile_size_zero 2 "decomposition.tile_size = \\[0, 16\\]; expected two integers"
  render ${_cfg}/tiny.toml --set decomposition.tile_size=[0,16])
tessera_cli_test(image_zero 2 "image.width = 0; expected an integer in \\[1, 65536\\]"
  render ${_cfg}/tiny.toml --set image.width=0 --set image.height=0)
tessera_cli_test(fov_zero 2 "camera.fov_deg = 0; expected a value in \\(0, 180\\)" render ${_cfg}/tiny.toml --set camera.fov_deg=0)
tessera_cli_test(fov_180 2 "camera.fov_deg = 180; expected a value in \\(0, 180\\)" render ${_cfg}/tiny.toml --set camera.fov_deg=180)
tessera_cli_test(bad_output_format 2 "-o x.jpg: unsupported image format" render ${_cfg}/tiny.toml -o x.jpg)
tessera_cli_test(bad_flag 2 "--frobnicate" render ${_cfg}/tiny.toml --frobnicate)
string(REPEAT 9 400 _400_nines)
# Numbers past what the code can hold are input errors naming what was given (issue 17).
tessera_cli_test(tf_span_beyond_float 2 "transfer_function: scalar values span \\[-1e\\+300, 1e\\+300\\]; expected ends within"
  render ${_cfg}/tiny.toml --set "transfer_function.points=[[-1e300,0,0,0,0],[1e300,1,1,1,1]]")
tessera_cli_test(tf_span_too_narrow 2 "scalar values span \\[0, 1e-36\\]; expected ends within .* a span of at least"
  render ${_cfg}/tiny.toml --set "transfer_function.points=[[0,0,0,0,0],[1e-36,1,1,1,1]]")
tessera_cli_test(raw_name_dims_overflow 2 "v_99999999999999999999x2x2_uint8.raw: the name says dims 99999999999999999999 x 2 x 2; expected at most 2\\^40"
  render ${_cfg}/missing_file.toml --set "volume.path=\"v_99999999999999999999x2x2_uint8.raw\"")
# Each axis under 2^40 but the product past 2^63 bytes (found by fuzzing: size_bytes() was -1).
tessera_cli_test(raw_name_bytes_overflow 2 "v_911212099999x9999992x2_uint8.raw: dims = \\[911212099999, 9999992, 2\\] of uint8 hold more than 2\\^63 bytes"
  render ${_cfg}/missing_file.toml --set "volume.path=\"v_911212099999x9999992x2_uint8.raw\"")
tessera_cli_test(memory_bound_beyond_double 2 "runtime.max_block_memory = .*; too large"
  render ${_cfg}/tiny.toml --set "runtime.max_block_memory=\"1${_400_nines} MiB\"")
tessera_cli_test(renders_png 0 "frame 1/1" render ${_cfg}/tiny.toml -o tiny.png --stats tiny.json)

# MPI: the same frame within one level at every rank count (mpirun -np 1 to 7 and 2 ranks x 2
# threads), with early termination and opacity culling at their defaults.
set(_mpi ${CMAKE_CURRENT_SOURCE_DIR}/mpi_ranks.sh)
add_test(NAME mpi.jet_same_image_at_every_rank_count
  COMMAND bash ${_mpi} ${_bin} ${_cfg}/mpi_jet.toml ${_work}/mpi_jet 1 1x1 2x1 3x1 4x1 5x1 6x1 7x1 2x2)
add_test(NAME mpi.brain_same_image_at_every_rank_count
  COMMAND bash ${_mpi} ${_bin} ${_cfg}/mpi_brain.toml ${_work}/mpi_brain 1 1x1 2x1 3x1 4x1 2x2)
add_test(NAME mpi.round_robin_distribution_same_image
  COMMAND bash ${_mpi} ${_bin} ${_cfg}/mpi_jet.toml ${_work}/mpi_rr 1 1x1 3x1 4x1
  -- --set decomposition.distribution="round-robin")
# Shaded frames (gradient lighting, issue 18): the same within one level at np 1 to 4.
add_test(NAME mpi.shaded_brain_same_image_at_every_rank_count
  COMMAND bash ${_mpi} ${_bin} ${_cfg}/mpi_brain.toml ${_work}/mpi_shaded_brain 1 1x1 2x1 3x1 4x1 2x2
  -- --set shading.enabled=true)
add_test(NAME mpi.shaded_jet_fixed_light_same_image_at_every_rank_count
  COMMAND bash ${_mpi} ${_bin} ${_cfg}/mpi_jet.toml ${_work}/mpi_shaded_jet 1 1x1 2x1 3x1 4x1
  -- --set shading.enabled=true --set "shading.light_direction=[-0.3,0.4,-1]")
set_tests_properties(mpi.jet_same_image_at_every_rank_count mpi.brain_same_image_at_every_rank_count
  mpi.round_robin_distribution_same_image mpi.shaded_brain_same_image_at_every_rank_count
  mpi.shaded_jet_fixed_light_same_image_at_every_rank_count PROPERTIES TIMEOUT 240 RUN_SERIAL TRUE)

# Orbits: every frame, not only the first, within one level at every rank count, for the task
# scheme (tiles one-sided and two-sided) and both baselines: frames are written tile by tile over
# earlier frames' pages, and one-sided tiles come through a window that is never zeroed.
add_test(NAME mpi.orbit_same_frames_at_every_rank_count
  COMMAND bash -c "FRAMES=5 bash ${_mpi} ${_bin} ${_cfg}/mpi_jet.toml ${_work}/orbit_task 1 1x1 2x1 3x1 && FRAMES=5 bash ${_mpi} ${_bin} ${_cfg}/mpi_jet.toml ${_work}/orbit_two_sided 1 1x1 3x1 -- --set composite.tile_transfer=\\\"two-sided\\\"")
add_test(NAME mpi.orbit_bsp_same_frames_at_every_rank_count
  COMMAND bash -c "for s in direct-send binary-swap; do FRAMES=5 bash ${_mpi} ${_bin} ${_cfg}/mpi_jet.toml ${_work}/orbit_bsp_$s 1 1x1 3x1 -- --set composite.scheme=\\\"bsp-$s\\\" --set optimize.opacity_culling=false --set render.termination_alpha=1.0 || exit 1; done")
set_tests_properties(mpi.orbit_same_frames_at_every_rank_count
  mpi.orbit_bsp_same_frames_at_every_rank_count PROPERTIES TIMEOUT 240 RUN_SERIAL TRUE)

# A failing or killed rank ends the whole job within 10 s with a non-zero exit and the message.
foreach(_case truncated rank_throws kill9 config_on_one_rank sigterm_one_rank sigint_convert write_fails
              sigterm_one_rank_named sigint_convert_named)
  add_test(NAME mpi.failure_${_case}_ends_job
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/failure.sh ${_bin} ${_cfg} ${_work}/failure ${_case})
  set_tests_properties(mpi.failure_${_case}_ends_job PROPERTIES TIMEOUT 90 RUN_SERIAL TRUE)
endforeach()
add_test(NAME mpi.two_sided_tile_transfer_same_image
  COMMAND bash ${_mpi} ${_bin} ${_cfg}/mpi_jet.toml ${_work}/mpi_two_sided 1 1x1 2x1 4x1
  -- --set composite.tile_transfer="two-sided")
set_tests_properties(mpi.two_sided_tile_transfer_same_image PROPERTIES TIMEOUT 240 RUN_SERIAL TRUE)
# Replicas in the node's shared memory: the same frames as private copies, one copy per node.
foreach(_np 2 3)
  add_test(NAME mpi.node_shared_blocks_np${_np}
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/node_shared.sh ${_bin} ${_cfg}/mpi_brain.toml ${_work}/node_shared_np${_np} ${_np})
  set_tests_properties(mpi.node_shared_blocks_np${_np} PROPERTIES TIMEOUT 120 RUN_SERIAL TRUE)
  # Offline: a rank renders blocks another rank of its node has in its cache.
  add_test(NAME mpi.node_shared_offline_np${_np}
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/node_shared.sh ${_bin} ${_cfg}/mpi_brain.toml ${_work}/node_shared_offline_np${_np} ${_np} offline "4 MiB")
  set_tests_properties(mpi.node_shared_offline_np${_np} PROPERTIES TIMEOUT 120 RUN_SERIAL TRUE)
endforeach()

# Every optimization on (np 1 and 3) against all off, rays stopping at the same alpha: 1 level.
add_test(NAME mpi.optimizations_keep_the_picture_jet
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/optimizations.sh ${_bin} ${_cfg}/mpi_jet.toml ${_work}/opt_jet 1)
add_test(NAME mpi.optimizations_keep_the_picture_opaque
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/optimizations.sh ${_bin} ${_cfg}/mpi_opaque.toml ${_work}/opt_opaque 1)
set_tests_properties(mpi.optimizations_keep_the_picture_jet mpi.optimizations_keep_the_picture_opaque
  PROPERTIES TIMEOUT 240 RUN_SERIAL TRUE)
tessera_cli_test(renders_exr 0 "frame 1/1" render ${_cfg}/tiny.toml -o tiny.exr)
add_test(NAME cli.orbit_writes_a_numbered_sequence
  COMMAND bash -c "rm -f orbit_0*.png && $<TARGET_FILE:tessera> render ${_cfg}/tiny.toml --orbit 3 -o orbit_%02d.png && test -s orbit_00.png && test -s orbit_01.png && test -s orbit_02.png && ! ls orbit_*.tmp* 2>/dev/null")
set_tests_properties(cli.orbit_writes_a_numbered_sequence PROPERTIES TIMEOUT 60 WORKING_DIRECTORY ${_work})
# Every printf integer field is a pattern: %4d pads with spaces, %3d with three; %d has no width.
add_test(NAME cli.orbit_numbers_follow_printf_widths
  COMMAND bash -c "rm -f w_*.png && $<TARGET_FILE:tessera> render ${_cfg}/tiny.toml --orbit 2 -o w_%4d.png && test -s 'w_   0.png' && test -s 'w_   1.png' && $<TARGET_FILE:tessera> render ${_cfg}/tiny.toml --orbit 2 -o w_%012d.png && test -s w_000000000001.png && $<TARGET_FILE:tessera> render ${_cfg}/tiny.toml --orbit 2 -o w_%d.png && test -s w_1.png")
set_tests_properties(cli.orbit_numbers_follow_printf_widths PROPERTIES TIMEOUT 60 WORKING_DIRECTORY ${_work})
# Resource bounds: frame buffers beyond the machine's memory are refused up front (after the
# warning that such a step would take up to 1e14 samples a frame).
tessera_cli_test(image_beyond_memory_is_refused 2 "image.width x image.height = 65536 x 65536: rank 0's frame buffers take 128.0 GiB" render ${_cfg}/tiny.toml --set image.width=65536 --set image.height=65536 --set render.step=1e-6)
tessera_cli_test(tiny_step_warns 2 "render.step = 1e-06 gives up to .* samples a frame" render ${_cfg}/tiny.toml --set image.width=65536 --set image.height=65536 --set render.step=1e-6)
# An orbit whose elevation tilts the view onto up is refused before any frame, naming it.
tessera_cli_test(orbit_onto_up_is_refused 2 "camera.orbit.*frame 0 of 2: camera.up = .* parallel to the view direction" render ${_cfg}/tiny.toml --orbit 4 --set "camera.position=[100,0,0]" --set "camera.look_at=[0,0,0]" --set "camera.up=[0,0,1]" --set "camera.orbit={frames=2,axis=[1,0,0],elevation_deg=0.0}")

# Offline mode and the volume formats: raw, bricked, NRRD, NIfTI and HDF5 copies of the procedural
# volume and of the brain render the same frames, exactly, in-situ and offline, at np 1 and 2.
foreach(_volume jet brain)
  add_test(NAME mpi.formats_offline_equals_in_situ_${_volume}
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/formats.sh ${_bin} $<TARGET_FILE:tessera_write_volume> ${_work} ${_volume})
  set_tests_properties(mpi.formats_offline_equals_in_situ_${_volume} PROPERTIES TIMEOUT 600 RUN_SERIAL TRUE)
endforeach()

# Every bad-file case of every format: exit code 2 and a message naming the file and the problem,
# in-situ and offline (bad_files.sh makes the damaged file). Patterns are extended regular
# expressions; "." stands for the messages' semicolons, which CMake lists cannot hold.
set(_bad_files
  "raw_directory|d_12x10x8_uint16.raw: is a directory"
  "nrrd_truncated|v.nrrd: file size is 2040 bytes. expected 2050"
  "nrrd_dims_mismatch|v.nrrd: file size is 2050 bytes. expected 2290 = .* 12x10x9 voxels"
  "nrrd_unsupported_type|v.nrrd:3: type = \"int64\". expected int8, uint8"
  "nrrd_unsupported_encoding|v.nrrd:8: encoding = \"bzip2\". expected raw or gzip"
  "nrrd_gzip_truncated|v.gz.nrrd: the gzip stream is truncated"
  "nrrd_detached_missing_data|v.nhdr:9: data file: .*v.raw: cannot open"
  "nrrd_directory|d.nrrd: is a directory"
  "nifti_truncated|v.nii: file size is 2262 bytes. expected 2272"
  "nifti_dims_mismatch|v.nii: file size is 2272 bytes. expected 2512 = .* 12x10x9 voxels"
  "nifti_unsupported_type|v.nii: datatype = 128 \\(RGB24\\). expected uint8"
  "nifti_gz_truncated|v.nii.gz: the gzip stream is truncated"
  "nifti_directory|d.nii: is a directory"
  "hdf5_truncated|v.h5: HDF5 cannot open the file \\(truncated file"
  "hdf5_missing_dataset|v.h5: has no object \"/density\""
  "hdf5_not_3d|v.h5: dataset \"/plane\": shape is \\[10, 12\\] \\(2 dimensions\\). expected 3"
  "hdf5_unsupported_type|v.h5: dataset \"/int64\": type is 8-byte integer"
  "hdf5_group|v.h5: dataset \"/\": is a group"
  "hdf5_directory|d.h5: is a directory"
  "bricked_truncated|v.tsb: truncated or corrupt: block 17 at byte"
  "bricked_foreign|v.tsb: not a Tessera bricked volume"
  "bricked_directory|d.tsb: is a directory"
  "raw_fifo|f_12x10x8_uint16.raw: is not a regular file \\(a FIFO, device or socket\\)"
  "nrrd_fifo|f.nrrd: is not a regular file"
  "nrrd_detached_fifo|v.raw: is not a regular file"
  "nifti_fifo|f.nii: is not a regular file"
  "hdf5_fifo|f.h5: is not a regular file"
  "bricked_fifo|f.tsb: is not a regular file"
  "fuzz_nifti2_dim0_past_7|r.nii: dim\\[0\\] = 8195. expected a 3D image"
  "fuzz_nifti2_dim0_768|r.nii: dim\\[0\\] = 768. expected a 3D image"
  "fuzz_nifti_vox_offset_overflow|r.nii: bytes before the voxels \\(vox_offset\\) 8246779703540740722. expected 0 up to"
  "fuzz_nifti_extension_claim|r.nii: the header extension at byte 544 claims 541061120 bytes, past the end of the file"
  "fuzz_bricked_block_count|r.tsb: header says 2 blocks. dims 50331649x9x8 with block size 8x8x8 give 6291456")
foreach(_entry ${_bad_files})
  string(FIND "${_entry}" "|" _bar)
  string(SUBSTRING "${_entry}" 0 ${_bar} _case)
  math(EXPR _start "${_bar} + 1")
  string(SUBSTRING "${_entry}" ${_start} -1 _pattern)
  add_test(NAME cli.bad_file_${_case}
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/bad_files.sh ${_bin} $<TARGET_FILE:tessera_write_volume> ${_work} ${_case} "${_pattern}")
  set_tests_properties(cli.bad_file_${_case} PROPERTIES TIMEOUT 60)
endforeach()

# tessera convert: the shipped offline brain config renders its converted copy; bad arguments.
add_test(NAME cli.brain_offline_config_renders
  COMMAND bash -c "$<TARGET_FILE:tessera> convert ${PROJECT_SOURCE_DIR}/configs/brain.toml brain.tsb && $<TARGET_FILE:tessera> render ${PROJECT_SOURCE_DIR}/configs/brain_offline.toml --set volume.path=\\\"${_work}/brain.tsb\\\" --set image.width=320 --set image.height=180 -o brain_offline.png --stats brain_offline.json && grep -q cache_misses brain_offline.json && test -s brain_offline.png")
set_tests_properties(cli.brain_offline_config_renders PROPERTIES TIMEOUT 120 WORKING_DIRECTORY ${_work})
tessera_cli_test(convert_bad_output 2 "out.vtk: tessera convert writes a bricked volume \\(\\*.tsb\\) or a raw copy"
  convert ${_cfg}/tiny.toml out.vtk)
tessera_cli_test(convert_raw_needs_dims 2 "expect.sh: the name does not say dims and type.*--dims X,Y,Z and --type"
  convert ${_expect} data.tsb --format raw)
tessera_cli_test(convert_dims_count 2 "--dims has 2 values. expected X,Y,Z"
  convert ${_cfg}/short_9x9x9_uint8.raw data.tsb --dims 9,9 --type uint8)
# Block sizes at the ends of the range: a size near 2^63 is one block (no overflow, not "0
# blocks"), renders in-situ and offline like the procedural original; [1,1,1] on a large
# volume is refused by its block count, not by std::bad_alloc.
add_test(NAME cli.huge_block_size_is_one_block
  COMMAND bash -c "$<TARGET_FILE:tessera> convert ${_cfg}/tiny.toml huge_bs.tsb --block-size 9223372036854775807 2>&1 | grep -q ' as 1 blocks of ' && $<TARGET_FILE:tessera> render ${_cfg}/tiny.toml --set 'decomposition.block_size=[1000,1000,1000]' -o huge_ref.png && printf '[volume]\\npath = \"huge_bs.tsb\"\\n' > huge_bs.toml && sed -n '/^\\[transfer_function\\]/,\$p' ${_cfg}/tiny.toml | grep -v block_size >> huge_bs.toml && $<TARGET_FILE:tessera> render huge_bs.toml -o huge_insitu.png && $<TARGET_FILE:tessera> render huge_bs.toml --set 'volume.mode=\"offline\"' -o huge_offline.png && cmp huge_ref.png huge_insitu.png && cmp huge_ref.png huge_offline.png")
set_tests_properties(cli.huge_block_size_is_one_block PROPERTIES TIMEOUT 60 WORKING_DIRECTORY ${_work})
tessera_cli_test(tiny_block_size_refused_by_count 2 "decomposition.block_size = \\[1, 1, 1\\] gives 8577357823 blocks; expected at most 2\\^24" render ${_cfg}/tiny.toml --set "decomposition.block_size=[1,1,1]" --set "volume.procedural={dims=[2048,2048,2048]}")
tessera_cli_test(convert_missing_input 2 "nope.nrrd: input volume not found" convert nope.nrrd out.tsb)
tessera_cli_test(convert_hdf5_needs_dataset 2 "expect.sh: HDF5 input needs --dataset"
  convert ${_expect} out.tsb --format hdf5)
tessera_cli_test(convert_bad_block_size 2 "--block-size 0x16x16: expected at least 1 cell per axis"
  convert ${_cfg}/tiny.toml out.tsb --block-size 0,16,16)

# The in-situ example: frames at np 1, 2 (2 blocks per rank), 4 within one level, render_async =
# render, and the API's frame from memory = the CLI's frame from the same field on disk.
add_test(NAME mpi.gray_scott_in_situ_example
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/gray_scott.sh $<TARGET_FILE:gray_scott> ${_bin} ${_work})
set_tests_properties(mpi.gray_scott_in_situ_example PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE)
# The Slurm batch script's own logic (PMI choice, the stats name), with a stand-in srun.
add_test(NAME cli.slurm_script_picks_pmi_and_names_stats
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/slurm_script.sh ${PROJECT_SOURCE_DIR} ${_work})
set_tests_properties(cli.slurm_script_picks_pmi_and_names_stats PROPERTIES TIMEOUT 30)
# The batch script under a real single-node Slurm (slurmctld + slurmd + munge, started and stopped
# by the test): a job that completes with its frames and stats, and one whose rank fails.
add_test(NAME cli.slurm_cluster_runs_the_batch_script_and_fails_a_failing_job
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/slurm_cluster.sh ${PROJECT_SOURCE_DIR} ${_bin} ${_work})
set_tests_properties(cli.slurm_cluster_runs_the_batch_script_and_fails_a_failing_job PROPERTIES
  TIMEOUT 300 SKIP_RETURN_CODE 77 RUN_SERIAL TRUE LABELS slurm)
# Time series (--timesteps): three Gray-Scott steps, in-situ = offline (raw and .tsb, np 1 and
# 2), one stats entry per step; a missing, short or mismatched step and bad ranges are exit 2.
add_test(NAME mpi.time_series_in_situ_equals_offline
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/time_series.sh $<TARGET_FILE:gray_scott> ${_bin} ${_work})
set_tests_properties(mpi.time_series_in_situ_equals_offline PROPERTIES TIMEOUT 300 RUN_SERIAL TRUE)

# The bulk-synchronous baseline under mpirun: the same picture at every rank count, and exactly
# the task scheme's picture (no opacity culling or early termination in either).
add_test(NAME mpi.bsp_direct_send_same_image
  COMMAND bash -c "bash ${_mpi} ${_bin} ${_cfg}/mpi_jet.toml ${_work}/mpi_bsp 0 1x1 2x1 3x1 4x1 -- --set composite.scheme=\\\"bsp-direct-send\\\" --set optimize.opacity_culling=false --set render.termination_alpha=1.0 && source ${PROJECT_SOURCE_DIR}/scripts/env.sh && mpirun -np 3 ${_bin} render ${_cfg}/mpi_jet.toml -o ${_work}/mpi_bsp/task_np3.png --set optimize.opacity_culling=false --set render.termination_alpha=1.0 && idiff -fail 0 -warn 0 ${_work}/mpi_bsp/np3x1.png ${_work}/mpi_bsp/task_np3.png")
set_tests_properties(mpi.bsp_direct_send_same_image PROPERTIES TIMEOUT 240 RUN_SERIAL TRUE)
tessera_cli_test(bad_scheme 2 "composite.scheme = \"radix-k\". expected \"task\""
  render ${_cfg}/tiny.toml --set composite.scheme=\"radix-k\")
add_test(NAME mpi.bsp_binary_swap_same_image
  COMMAND bash -c "bash ${_mpi} ${_bin} ${_cfg}/mpi_jet.toml ${_work}/mpi_swap 0 1x1 2x1 3x1 4x1 -- --set composite.scheme=\\\"bsp-binary-swap\\\" --set optimize.opacity_culling=false --set render.termination_alpha=1.0 && idiff -fail 0 -warn 0 ${_work}/mpi_swap/np3x1.png ${_work}/mpi_bsp/task_np3.png")
set_tests_properties(mpi.bsp_binary_swap_same_image PROPERTIES TIMEOUT 240 RUN_SERIAL TRUE DEPENDS mpi.bsp_direct_send_same_image)
tessera_cli_test(bsp_offline_refused 2 "composite.scheme = \"bsp-direct-send\" renders in-situ blocks only"
  render ${_cfg}/tiny.toml --set composite.scheme=\"bsp-direct-send\" --set volume.mode=\"offline\")

# The trace under mpirun: worker lanes and the MPI progress agent's lane of sends and receives.
add_test(NAME mpi.trace_has_worker_and_progress_lanes
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/trace.sh ${_bin} ${_cfg}/mpi_jet.toml ${_work}/mpi_trace)
set_tests_properties(mpi.trace_has_worker_and_progress_lanes PROPERTIES TIMEOUT 120 RUN_SERIAL TRUE)

# What got in a new user's way (issue 18): convert --spacing, a config spacing for a file without
# one, --set of volume.path replacing volume.procedural.
foreach(_case convert_spacing hdf5_spacing set_replaces_source)
  add_test(NAME cli.friction_${_case}
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/friction.sh ${_bin} $<TARGET_FILE:tessera_write_volume> ${_cfg} ${_work}/friction ${_case})
  set_tests_properties(cli.friction_${_case} PROPERTIES TIMEOUT 120)
endforeach()

# A detached NRRD header's data file as the NRRD specification has it: ../, absolute, byte skip -1.
add_test(NAME cli.nrrd_data_file_paths_follow_the_spec
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/nrrd_paths.sh ${_bin} $<TARGET_FILE:tessera_write_volume> ${_work})
set_tests_properties(cli.nrrd_data_file_paths_follow_the_spec PROPERTIES TIMEOUT 60)

# A config and a volume whose paths are not UTF-8 render (the stats name them with U+FFFD).
add_test(NAME cli.non_utf8_paths_render
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/non_utf8.sh ${_bin} ${_cfg} ${_work})
set_tests_properties(cli.non_utf8_paths_render PROPERTIES TIMEOUT 60)
