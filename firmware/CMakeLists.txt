# NavHD Cortex-M4 firmware.
#   Host build (tests, fuzzing):  cmake -S firmware -B build/firmware-host -DNAVHD_SANITIZE=ON
#   Board images:                 cmake -S firmware -B build/firmware-nrf52833
#                                   -DCMAKE_TOOLCHAIN_FILE=firmware/cmake/arm-none-eabi.cmake
#                                   -DNAVHD_BOARD=nrf52833          (or mps2-an386)
# scripts/firmware.sh drives both and regenerates the message code and tables first.
cmake_minimum_required(VERSION 3.20)
project(navhd_firmware C)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)

set(NAVHD_CORE_SOURCES
    src/crc32.c src/cobs.c src/frame.c src/msgs.c src/model.c src/infer.c src/sin_table.c
    src/adapt.c
    src/dnn_int8.c src/reacthd.c)

if(CMAKE_CROSSCOMPILING)
    include(cmake/board.cmake)
else()
    include(cmake/host.cmake)
endif()
