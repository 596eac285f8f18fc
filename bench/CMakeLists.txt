find_package(benchmark REQUIRED)
file(GLOB FGN_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(src ${FGN_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(fgn_${name} ${src})
  target_link_libraries(fgn_${name} PRIVATE fgn_core benchmark::benchmark)
  target_include_directories(fgn_${name} PRIVATE ${CMAKE_SOURCE_DIR}/host ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(fgn_${name} PRIVATE FGN_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
endforeach()

if(FGN_BUILD_TESTS)
  add_test(NAME Bench.ProgramsRefuseBadInput
           COMMAND ${CMAKE_SOURCE_DIR}/tests/cli/bench_errors.sh $<TARGET_FILE:fgn_bench_fgn>
                   $<TARGET_FILE:fgn_bench_mps> ${CMAKE_BINARY_DIR}/bench_errors)
  set_tests_properties(Bench.ProgramsRefuseBadInput PROPERTIES TIMEOUT 300 ENVIRONMENT "OMP_NUM_THREADS=2")
endif()
