# libFuzzer targets (clang only: configure with -DRATSLAM_FUZZ=ON, which also builds
# everything with -fsanitize=fuzzer-no-link for coverage; add RATSLAM_SANITIZE for ASan
# and UBSan). scripts/sanitize.sh address builds and runs them; each runs as a CTest
# (run_target.sh) for RATSLAM_FUZZ_SECONDS over a copy of its corpus, after replaying every
# input kept in fuzz/corpus/<target>/ (seeds, and regressions of crashes found and fixed).
set(RATSLAM_FUZZ_SECONDS 20 CACHE STRING "Seconds each fuzz target runs under ctest")

function(ratslam_fuzz_target name)
  add_executable(${name} ${name}.cc)
  target_link_libraries(${name} PRIVATE ${ARGN})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  ratslam_warnings(${name})
  set(corpus ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  set(work ${CMAKE_CURRENT_BINARY_DIR}/${name}_corpus)
  add_test(NAME Fuzz.${name}
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_target.sh $<TARGET_FILE:${name}> ${corpus}
                   ${CMAKE_CURRENT_BINARY_DIR}/${name}_corpus ${RATSLAM_FUZZ_SECONDS})
  # The exit status decides (a PASS_REGULAR_EXPRESSION would make CTest ignore it); a
  # sanitizer's report fails the test even where the target exits 0.
  set_tests_properties(Fuzz.${name} PROPERTIES
                       FAIL_REGULAR_EXPRESSION "ERROR: (AddressSanitizer|UndefinedBehaviorSanitizer|libFuzzer)|runtime error|SUMMARY:")
endfunction()

ratslam_fuzz_target(fuzz_image ratslam_server)
ratslam_fuzz_target(fuzz_config ratslam_server)
ratslam_fuzz_target(fuzz_stream ratslam_server)
ratslam_fuzz_target(fuzz_database ratslam_storage)
ratslam_fuzz_target(fuzz_import ratslam_storage)
ratslam_fuzz_target(fuzz_bag ratslam_dataset)
