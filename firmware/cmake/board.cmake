# Board images: the application for NAVHD_BOARD, and the bench images (one per model: the
# inference kernel + its model + a minimal main, linked the same way) for the Table IV harness.
set(NAVHD_BOARD "nrf52833" CACHE STRING "nrf52833 or mps2-an386")
set_property(CACHE NAVHD_BOARD PROPERTY STRINGS nrf52833 mps2-an386)

# -Os for the image as a whole, -O2 for the kernels (navhd_kernel_options) where the
# instruction count matters more than a few bytes (with -O2's own inlining). With LTO (below)
# -Os still inlines across files what it finds small and splits functions in two (partial
# inlining: an extra call in infer.c's path): -fno-inline-small-functions -fno-partial-inlining
# -fno-ipa-sra took navhd_fw_lite 10,492 -> 10,416 B, navhd_fw 12,832 -> 12,736 B, and 8
# instructions off each inference.
set(NAVHD_COMMON_FLAGS -Os -fno-inline-small-functions -fno-partial-inlining -fno-ipa-sra
    -ffreestanding -fno-common -ffunction-sections -fdata-sections
    -fno-tree-loop-distribute-patterns -ffp-contract=off -fstack-usage -fcallgraph-info=su -Wall -Wextra -Werror
    -Wno-sign-conversion -g)
set(NAVHD_KERNEL_FLAGS -O2 -finline-small-functions -fpartial-inlining -fipa-sra)
# Link-time optimization: the image's C is one unit at link time (functions with one caller
# inlined across files, constants propagated into the rest): navhd_fw_lite 10,690 -> 10,492 B,
# navhd_fw 13,210 -> 12,832 B. Per function the compile options still hold. The entry points
# the tests and the bench call by symbol are NAVHD_NOIPA (model.h). The C library stays out of
# it: GCC emits memset/memcpy calls late (struct copies), after LTO has dropped what nothing
# called. (Reset_Handler, with main inlined, has a compiler barrier after its .data/.bss
# loops.) The stack report (-fcallgraph-info) then comes from the link, into the target's
# CMakeFiles folder (bench/bench_firmware.py reads it there).
set(NAVHD_LTO_FLAGS -flto -flto-partition=one)
set(NAVHD_NO_LTO_SOURCES boards/common/libc_min.c)
# The baselines' kernels stay out too, so that Table IV measures them as before (inside LTO
# GCC clones them for their bench models' known addresses: the DNN took 125,268 -> 126,898
# instructions). NavHD's kernel is assembly either way.
set(NAVHD_BASELINE_SOURCES src/dnn_int8.c src/reacthd.c)
set(NAVHD_LINKER_SCRIPT ${CMAKE_CURRENT_SOURCE_DIR}/boards/common/cm4.ld)

set(NAVHD_MODEL_DIR ${CMAKE_CURRENT_SOURCE_DIR}/models CACHE PATH
    "folder with navhd_model_blob.h (from navhd export)")
set(NAVHD_BENCH_MODEL_DIR ${CMAKE_BINARY_DIR}/bench-models CACHE PATH
    "folder with bench_models.h (python -m navhd.export.bench_models)")

function(navhd_image target)
    cmake_parse_arguments(ARG "" "" "SOURCES;KERNELS;DEFINES" ${ARGN})
    add_executable(${target} ${ARG_SOURCES} ${ARG_KERNELS}
                   boards/common/startup_cm4.c boards/common/libc_min.c)
    set_target_properties(${target} PROPERTIES SUFFIX ".elf")
    target_include_directories(${target} PRIVATE include ${NAVHD_MODEL_DIR} bench
                               ${NAVHD_BENCH_MODEL_DIR})
    target_compile_options(${target} PRIVATE ${NAVHD_COMMON_FLAGS} ${NAVHD_LTO_FLAGS})
    target_compile_definitions(${target} PRIVATE ${ARG_DEFINES})
    set_source_files_properties(${ARG_KERNELS} TARGET_DIRECTORY ${target}
                                PROPERTIES COMPILE_OPTIONS "${NAVHD_KERNEL_FLAGS}")
    set_source_files_properties(${NAVHD_NO_LTO_SOURCES} TARGET_DIRECTORY ${target}
                                PROPERTIES COMPILE_OPTIONS "-fno-lto")
    set_source_files_properties(${NAVHD_BASELINE_SOURCES} TARGET_DIRECTORY ${target}
                                PROPERTIES COMPILE_OPTIONS "${NAVHD_KERNEL_FLAGS};-fno-lto")
    target_link_options(${target} PRIVATE -T${NAVHD_LINKER_SCRIPT} -Wl,--gc-sections
                        -Wl,-Map=$<TARGET_FILE:${target}>.map ${NAVHD_LTO_FLAGS} -Os
                        -fno-inline-small-functions -fno-partial-inlining -fno-ipa-sra
                        -ffunction-sections -fdata-sections -fstack-usage -fcallgraph-info=su
                        -dumpdir ${CMAKE_CURRENT_BINARY_DIR}/CMakeFiles/${target}.dir/)
    target_link_libraries(${target} PRIVATE gcc)
    set_target_properties(${target} PROPERTIES LINK_DEPENDS ${NAVHD_LINKER_SCRIPT})
    add_custom_command(TARGET ${target} POST_BUILD
        COMMAND ${CMAKE_OBJCOPY} -O binary $<TARGET_FILE:${target}> $<TARGET_FILE_DIR:${target}>/${target}.bin
        COMMAND ${CMAKE_SIZE} -A $<TARGET_FILE:${target}> > $<TARGET_FILE_DIR:${target}>/${target}.size)
endfunction()

enable_language(ASM)
set(NAVHD_KERNELS src/infer_m4.S src/sin_table.c)
set(NAVHD_SUPPORT src/infer.c src/crc32.c src/cobs.c src/frame.c src/msgs.c src/model.c src/app.c
    src/adapt.c)

if(NAVHD_BOARD STREQUAL "nrf52833")
    set(NAVHD_BOARD_SOURCES boards/nrf52833/hal_nrf52833.c)
elseif(NAVHD_BOARD STREQUAL "mps2-an386")
    set(NAVHD_BOARD_SOURCES boards/mps2-an386/hal_mps2.c)
else()
    message(FATAL_ERROR "unknown NAVHD_BOARD ${NAVHD_BOARD}")
endif()

navhd_image(navhd_fw
    SOURCES boards/common/main.c ${NAVHD_BOARD_SOURCES} ${NAVHD_SUPPORT}
    KERNELS ${NAVHD_KERNELS} DEFINES NAVHD_WIRE_DEVICE=1)

# The same application without on-board learning (its flash is measured beside the full one).
navhd_image(navhd_fw_lite
    SOURCES boards/common/main.c ${NAVHD_BOARD_SOURCES} ${NAVHD_SUPPORT}
    KERNELS ${NAVHD_KERNELS} DEFINES NAVHD_WIRE_DEVICE=1 NAVHD_WITH_ADAPT=0)

# Bench images: same startup, linker script and flags for every model (Table IV harness).
navhd_image(bench_navhd SOURCES bench/bench_main.c src/model.c src/crc32.c src/infer.c
    KERNELS ${NAVHD_KERNELS} DEFINES NAVHD_BENCH_NAVHD=1)
# On-board learning: navhd_infer_keep and one navhd_adapt_update (bench_firmware.py counts both).
navhd_image(bench_adapt SOURCES bench/bench_main.c src/model.c src/crc32.c src/infer.c src/adapt.c
    KERNELS ${NAVHD_KERNELS} DEFINES NAVHD_BENCH_NAVHD=1 NAVHD_BENCH_ADAPT=1)
navhd_image(bench_dnn SOURCES bench/bench_main.c KERNELS src/dnn_int8.c
    DEFINES NAVHD_BENCH_DNN=1)
navhd_image(bench_reacthd SOURCES bench/bench_main.c src/infer.c KERNELS src/reacthd.c src/infer_m4.S src/sin_table.c
    DEFINES NAVHD_BENCH_REACTHD=1)
