# Host build of the portable core: cmocka tests under ASan + UBSan, and the libFuzzer target.
option(NAVHD_SANITIZE "build with AddressSanitizer and UndefinedBehaviorSanitizer" ON)
option(NAVHD_FUZZ "build the libFuzzer frame-decoder target (needs clang)" OFF)

set(NAVHD_WARNINGS -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion
    -ffp-contract=off)
add_compile_options(${NAVHD_WARNINGS})
if(NAVHD_SANITIZE)
    add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all
                        -fno-omit-frame-pointer)
    add_link_options(-fsanitize=address,undefined)
endif()

add_library(navhd_core STATIC ${NAVHD_CORE_SOURCES})
target_include_directories(navhd_core PUBLIC include)
# Same kernel as on the Cortex-M4, with the DSP instructions modelled in C.
target_compile_definitions(navhd_core PUBLIC NAVHD_EMULATE_DSP=1)

add_library(navhd_app STATIC src/app.c test/host_board.c)
target_link_libraries(navhd_app PUBLIC navhd_core)
target_include_directories(navhd_app PUBLIC test)

find_library(CMOCKA_LIB cmocka REQUIRED)
enable_testing()
foreach(t test_codec test_infer test_app test_baselines test_adapt test_early_exit)
    add_executable(${t} test/${t}.c)
    target_link_libraries(${t} PRIVATE navhd_app ${CMOCKA_LIB} m)
    target_include_directories(${t} PRIVATE test)
    add_test(NAME ${t} COMMAND ${t})
    set_tests_properties(${t} PROPERTIES TIMEOUT 60)
endforeach()

if(NAVHD_FUZZ)
    add_executable(fuzz_frame test/fuzz_frame.c ${NAVHD_CORE_SOURCES})
    target_include_directories(fuzz_frame PRIVATE include)
    target_compile_options(fuzz_frame PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(fuzz_frame PRIVATE -fsanitize=fuzzer,address,undefined)
    add_executable(make_fuzz_seeds test/make_fuzz_seeds.c)
    target_include_directories(make_fuzz_seeds PRIVATE include test)
    set(NAVHD_FUZZ_SEEDS ${CMAKE_BINARY_DIR}/fuzz_seeds)
    set(NAVHD_FUZZ_CORPUS ${CMAKE_BINARY_DIR}/fuzz_corpus)
    file(MAKE_DIRECTORY ${NAVHD_FUZZ_SEEDS} ${NAVHD_FUZZ_CORPUS})
    add_custom_command(TARGET make_fuzz_seeds POST_BUILD
                       COMMAND make_fuzz_seeds ${NAVHD_FUZZ_SEEDS})
    add_dependencies(fuzz_frame make_fuzz_seeds)
    # Brief run inside the tests; `scripts/firmware.sh fuzz SECONDS` runs it for longer.
    add_test(NAME fuzz_frame_brief
             COMMAND fuzz_frame -runs=100000 -max_len=1200 -seed=1
                     ${NAVHD_FUZZ_CORPUS} ${NAVHD_FUZZ_SEEDS})
    set_tests_properties(fuzz_frame_brief PROPERTIES TIMEOUT 90)
endif()
