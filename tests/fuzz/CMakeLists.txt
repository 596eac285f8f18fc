# libFuzzer targets of the input readers (scripts/test-sanitizers.sh runs each for a bounded time).
foreach(target scene mesh npz)
  add_executable(fgn_fuzz_${target} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_${target}.cpp)
  target_link_libraries(fgn_fuzz_${target} PRIVATE fgn_core)
  target_compile_options(fgn_fuzz_${target} PRIVATE -fsanitize=fuzzer)
  target_link_options(fgn_fuzz_${target} PRIVATE -fsanitize=fuzzer)
endforeach()
