# firmware_c: the explicit NMPC law in C99 (hand-written evaluator + generated tables).
#
#   make              build/libenmpc.so        shared library for ctypes (ecu/firmware.py), and
#                     build/roads/R/libenmpc.so for every road R of generated/R/
#   make roads        the roads' libraries only
#   make asan         build/libenmpc_asan.so   the same with AddressSanitizer + UBSan (tests)
#   make bench        build/enmpc_bench        native timing loop (brakehil bench)
#   make mcu          build/mcu/enmpc_mcu.elf  Cortex-M4F cross-build (arm-none-eabi-gcc), prints flash/RAM
#   make cppcheck     static analysis incl. the MISRA C:2012 addon, must be clean
#                     (suppressions justified next to them or in cppcheck.supp)
#
# GEN_DIR selects the generated tables (default: the committed law); BUILD_DIR the output
# directory. Tests build synthetic laws with GEN_DIR=... BUILD_DIR=... .
# Roads: every subdirectory R of GEN_DIR with generated tables (brakehil codegen --road R: the
# law of one road friction, ecu/explicit/roads) is built by `make` too, the same sources
# compiled against R's tables, into BUILD_DIR/roads/R/libenmpc.so.
# The generated files (the law's tables, enmpc_abi.h, and include/enmpc_consts.h, the same for
# every law) come from `brakehil codegen`; this
# Makefile never runs Python, so it builds on a machine with only a C compiler.

CC ?= cc
GEN_DIR ?= generated
BUILD_DIR ?= build

CSTD := -std=c99
WARN := -Wall -Wextra -Werror -pedantic -Wshadow -Wstrict-prototypes -Wmissing-prototypes
CPPFLAGS_ALL := -Iinclude -Isrc -I$(GEN_DIR)
CORE_SRCS := $(wildcard src/*.c)
CORE_HDRS := $(wildcard include/*.h src/*.h)
SRCS := $(CORE_SRCS) $(GEN_DIR)/enmpc_law_data.c
# Only the functions marked ENMPC_API are exported from the shared libraries.
SHARED := -fvisibility=hidden -DENMPC_SHARED
HDRS := $(CORE_HDRS) $(GEN_DIR)/enmpc_law_data.h $(GEN_DIR)/enmpc_abi.h

ARM_CC := arm-none-eabi-gcc
ARM_SIZE := arm-none-eabi-size
ARM_FLAGS := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -Os \
             -ffunction-sections -fdata-sections -fstack-usage
MCU_DIR := $(BUILD_DIR)/mcu

ROADS := $(patsubst $(GEN_DIR)/%/enmpc_law_data.c,%,$(wildcard $(GEN_DIR)/*/enmpc_law_data.c))
ROAD_LIBS := $(foreach r,$(ROADS),$(BUILD_DIR)/roads/$(r)/libenmpc.so)

.PHONY: all roads asan bench mcu cppcheck clean

all: $(BUILD_DIR)/libenmpc.so $(ROAD_LIBS)

roads: $(ROAD_LIBS)

$(BUILD_DIR)/libenmpc.so: $(SRCS) $(HDRS) Makefile
	@mkdir -p $(BUILD_DIR)
	$(CC) $(CSTD) -O2 $(WARN) -fPIC -shared $(SHARED) $(CPPFLAGS_ALL) -o $@ $(SRCS) -lm

$(BUILD_DIR)/roads/%/libenmpc.so: $(CORE_SRCS) $(CORE_HDRS) $(GEN_DIR)/%/enmpc_law_data.c \
  $(GEN_DIR)/%/enmpc_law_data.h $(GEN_DIR)/%/enmpc_abi.h Makefile
	@mkdir -p $(dir $@)
	$(CC) $(CSTD) -O2 $(WARN) -fPIC -shared $(SHARED) -Iinclude -Isrc -I$(GEN_DIR)/$* -o $@ \
	  $(CORE_SRCS) $(GEN_DIR)/$*/enmpc_law_data.c -lm

asan: $(BUILD_DIR)/libenmpc_asan.so

$(BUILD_DIR)/libenmpc_asan.so: $(SRCS) $(HDRS) Makefile
	@mkdir -p $(BUILD_DIR)
	$(CC) $(CSTD) -O1 -g $(WARN) -fPIC -shared $(SHARED) -fsanitize=address,undefined -fno-sanitize-recover=all \
	  -fno-omit-frame-pointer $(CPPFLAGS_ALL) -o $@ $(SRCS) -lm

bench: $(BUILD_DIR)/enmpc_bench

$(BUILD_DIR)/enmpc_bench: $(SRCS) $(HDRS) bench/enmpc_bench.c Makefile
	@mkdir -p $(BUILD_DIR)
	$(CC) $(CSTD) -O2 $(WARN) -D_POSIX_C_SOURCE=199309L $(CPPFLAGS_ALL) -o $@ $(SRCS) bench/enmpc_bench.c -lm

# The same 16-bit tables as the host library; double arithmetic (software on the M4F).
mcu: $(SRCS) $(HDRS) mcu/main.c Makefile
	@command -v $(ARM_CC) >/dev/null || { echo "mcu: $(ARM_CC) not found (Debian: apt-get install gcc-arm-none-eabi)"; exit 1; }
	@mkdir -p $(MCU_DIR)
	@for f in $(SRCS); do \
	  $(ARM_CC) $(CSTD) $(WARN) $(ARM_FLAGS) -Iinclude -Isrc -I$(GEN_DIR) \
	    -c $$f -o $(MCU_DIR)/$$(basename $$f .c).o || exit 1; done
	$(ARM_CC) $(CSTD) $(WARN) $(ARM_FLAGS) -Iinclude -I$(GEN_DIR) \
	  -c mcu/main.c -o $(MCU_DIR)/main.o
	$(ARM_CC) $(ARM_FLAGS) --specs=nosys.specs -Wl,--gc-sections -o $(MCU_DIR)/enmpc_mcu.elf \
	  $(MCU_DIR)/*.o -lm
	@echo "controller objects (law + evaluator; flash = text + data, RAM = data + bss):"
	@ls $(MCU_DIR)/*.o | grep -v '/main\.o$$' | xargs $(ARM_SIZE) -t
	@echo "linked image (with newlib start-up, libm, soft double):"
	@$(ARM_SIZE) $(MCU_DIR)/enmpc_mcu.elf | tail -n 1
	@echo "stack, sum over all controller functions (an upper bound: no recursion):"
	@ls $(MCU_DIR)/*.su | grep -v '/main\.su$$' | xargs cat | awk '{s += $$(NF-1)} END {print "stack_bytes_bound", s}'

# General checks on everything; the MISRA C:2012 addon on the controller itself (src + tables;
# the host bench program uses stdio and is not controller code).
cppcheck:
	@mkdir -p $(BUILD_DIR)/cppcheck
	cppcheck --quiet --std=c99 --enable=warning,style,performance,portability,unusedFunction \
	  --error-exitcode=1 --inline-suppr --suppressions-list=cppcheck.supp \
	  -Iinclude -Isrc -I$(GEN_DIR) src $(GEN_DIR)/enmpc_law_data.c bench mcu
	cppcheck --quiet --std=c99 --addon=misra --error-exitcode=1 --inline-suppr \
	  --cppcheck-build-dir=$(BUILD_DIR)/cppcheck \
	  --suppressions-list=cppcheck.supp -Iinclude -Isrc -I$(GEN_DIR) \
	  src $(GEN_DIR)/enmpc_law_data.c

clean:
	rm -rf $(BUILD_DIR)
