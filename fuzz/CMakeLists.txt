# libFuzzer targets (clang only: configure with -DRATSLAM_FUZZ=ON, which also builds
# everything with -fsanitize=fuzzer-no-link for coverage; add RATSLAM_SANITIZE for ASan
# and UBSan). scripts/fuzz.sh builds and runs them; each runs as a CTest for
# RATSLAM_FUZZ_SECONDS over a copy of its corpus, after replaying every input kept in
# fuzz/corpus/<target>/ (seeds, and regressions of crashes found and fixed).
set(RATSLAM_FUZZ_SECONDS 30 CACHE STRING "Seconds each fuzz target runs under ctest")

function(ratslam_fuzz_target name)
  add_executable(${name} ${name}.cc)
  target_link_libraries(${name} PRIVATE ${ARGN})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  ratslam_warnings(${name})
  set(corpus ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
  set(work ${CMAKE_CURRENT_BINARY_DIR}/${name}_corpus)
  add_test(NAME Fuzz.${name}
           COMMAND sh -c "rm -rf ${work} && mkdir -p ${work} && cp ${corpus}/* ${work}/ && $<TARGET_FILE:${name}> -max_total_time=${RATSLAM_FUZZ_SECONDS} -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 ${work} 2>&1 | tail -25")
  set_tests_properties(Fuzz.${name} PROPERTIES PASS_REGULAR_EXPRESSION "stat::number_of_executed_units"
                       FAIL_REGULAR_EXPRESSION "ERROR: (AddressSanitizer|UndefinedBehaviorSanitizer|libFuzzer)|runtime error|SUMMARY:")
endfunction()

ratslam_fuzz_target(fuzz_image ratslam_server)
ratslam_fuzz_target(fuzz_config ratslam_server)
ratslam_fuzz_target(fuzz_stream ratslam_server)
ratslam_fuzz_target(fuzz_database ratslam_storage)
ratslam_fuzz_target(fuzz_import ratslam_storage)
