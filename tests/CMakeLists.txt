find_package(GTest REQUIRED)
include(GoogleTest)

file(GLOB FGN_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(fgn_tests ${FGN_TEST_SOURCES})
target_link_libraries(fgn_tests PRIVATE fgn_core GTest::gtest GTest::gtest_main nlohmann_json::nlohmann_json Eigen3::Eigen)
target_include_directories(fgn_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/host)
target_compile_definitions(fgn_tests PRIVATE FGN_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
                                             FGN_BINARY_DIR="${CMAKE_BINARY_DIR}")
# CUDA cases are named *Cuda* and skip with a reason on machines without a GPU.
gtest_discover_tests(fgn_tests DISCOVERY_TIMEOUT 120 WORKING_DIRECTORY ${CMAKE_BINARY_DIR})
