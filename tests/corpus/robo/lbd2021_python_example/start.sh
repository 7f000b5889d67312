#!/bin/bash
cd "$(dirname "$0")"
exec python3 -u controller.py
