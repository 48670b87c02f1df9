# The fuzz targets (docs/testing.md "Fuzzing"): one per parser of what a user or another rank
# hands over. With TESSERA_FUZZ=ON (clang) they are libFuzzer binaries (scripts/fuzz runs them);
# in the ordinary build each is linked with replay_main.cpp and replays its seed corpus and every
# input that ever crashed it (regressions/<target>) as a ctest test.
set(_fuzz_targets config transfer_function raw_name nrrd nifti bricked message)
set(_fuzz_libs_config tessera_cli_config)
set(_fuzz_libs_transfer_function tessera_cli_config)
set(_fuzz_libs_raw_name tessera_render)
set(_fuzz_libs_nrrd tessera_render)
set(_fuzz_libs_nifti tessera_render)
set(_fuzz_libs_bricked tessera_render)
set(_fuzz_libs_message tessera_composite)
if(TESSERA_FUZZ)
  add_custom_target(fuzzers)
endif()
foreach(_t IN LISTS _fuzz_targets)
  if(TESSERA_FUZZ)
    add_executable(fuzz_${_t} fuzz_${_t}.cpp)
    target_link_options(fuzz_${_t} PRIVATE -fsanitize=fuzzer)
    add_dependencies(fuzzers fuzz_${_t})
  else()
    add_executable(fuzz_${_t} fuzz_${_t}.cpp replay_main.cpp)
    add_test(NAME fuzz.${_t}_replays_corpus_and_regressions
      COMMAND fuzz_${_t} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${_t}
              ${CMAKE_CURRENT_SOURCE_DIR}/regressions/${_t})
    set_tests_properties(fuzz.${_t}_replays_corpus_and_regressions PROPERTIES
      TIMEOUT ${TESSERA_TEST_TIMEOUT} ENVIRONMENT "TMPDIR=${CMAKE_CURRENT_BINARY_DIR}")
  endif()
  target_link_libraries(fuzz_${_t} PRIVATE ${_fuzz_libs_${_t}} tessera_warnings)
endforeach()
